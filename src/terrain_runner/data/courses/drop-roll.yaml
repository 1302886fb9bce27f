# A 1.5 m drop for the drop-roll skill (the paper's drops: 0.9-2.0 m,
# Table 1). The runner starts on top of the ledge's platform, which runs from
# the course start (x = -3 m) to the edge at x = 15 m. In code:
# single_obstacle_course("drop-roll", height). Lengths in metres.
name: drop-roll
description: Start on a platform that drops 1.5 m at x = 15 m (drop-roll)
start_height: 1.5
length: 35.0
width: 4.0
obstacles:
  - type: ledge
    x: 15.0
    height: 1.5
    depth: 18.0
    width: 4.0
