# Global A* guidance: observe = show the path segment P_l in the FOV; reward = pay the r2 / r3 terms;
# replan = true re-anchors it at the robot every step. Every value is the schema's default:
# hybridnav/config.py::GuidanceSettings documents each key.
