# Ablation: path hidden (channel kept, goal still marked), only r1/collision/terminal rewards.
name: "off"
observe: false
reward: false
