# Ablation: path hidden (channel kept, goal still marked), only r1/collision/terminal rewards.
# guidance.replan must stay false here (there is no guidance to re-anchor).
name: "off"
observe: false
reward: false
