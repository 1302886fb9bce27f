# Terrain Runner course (lengths in m, yaw in degrees)
name: drop-roll
description: Start on a platform that drops 0.9 m at x = 40 m (drop-roll)
start_height: 0.9
length: 60.0
width: 4.0
obstacles:
- type: ledge
  x: 40.0
  height: 0.9
  depth: 43.0
  width: 4.0
