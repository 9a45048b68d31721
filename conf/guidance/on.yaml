# Global A* guidance: observe = show the path segment P_l in the FOV; reward = pay r2 / r3 terms.
name: "on"
observe: true
reward: true
