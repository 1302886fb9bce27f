# One vault box like the vault clip's: 0.7 m high, 0.4 m deep, 1.6 m wide
# (the paper's vaults: 0.6-1.0 m, Table 1). In code:
# single_obstacle_course("vault", height). Lengths in metres.
name: vault
description: One 0.7 m x 0.4 m x 1.6 m vault box at x = 15 m (vault)
start_height: 0.0
length: 35.4
width: 4.0
obstacles:
  - type: vault
    x: 15.0
    height: 0.7
    depth: 0.4
    width: 1.6
