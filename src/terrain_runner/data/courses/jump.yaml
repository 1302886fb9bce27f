# One step-up for the jump skill (the paper's jumps: 0.1-0.7 m, Table 1).
# In code: single_obstacle_course("jump", height). Lengths in metres.
name: jump
description: One 0.5 m step-up at x = 15 m (jump)
start_height: 0.0
length: 35.0
width: 4.0
obstacles:
  - type: step      # the ground is 0.5 m higher from the riser to the course end
    x: 15.0
    height: 0.5
    width: 4.0
