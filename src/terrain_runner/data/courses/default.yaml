# The default parkour course (the project brief): flat run, step up 0.5 m,
# run, speed-vault a 0.8 m box, run, drop 1.5 m off a ledge, run.
#
# Heights compose along x (see terrain_runner/world/course.py): the runner
# starts on a 1.0 m platform, the step raises the ground to 1.5 m, the vault
# box stands on the step top (its top at 2.3 m), and the ledge drops 1.5 m to
# the floor. Run-ups of 15-19 m leave the planner several running steps
# (paper §6). Lengths in metres.
name: default
description: Flat run, step up 0.5 m, vault a 0.8 m box, drop 1.5 m off a ledge, run out.
start_height: 1.0
length: 72.0
width: 4.0
obstacles:
  - type: step      # jump: ground 1.0 -> 1.5 m from x = 15 m to the ledge
    x: 15.0
    height: 0.5
    width: 4.0
  - type: vault     # vault: a 0.8 m box, 0.4 m deep, 1.6 m wide, on the step top
    x: 33.0
    height: 0.8
    depth: 0.4
    width: 1.6
  - type: ledge     # drop-roll: the last 2 m of the raised ground, edge at x = 52 m
    x: 52.0
    height: 1.5
    depth: 2.0
    width: 4.0
