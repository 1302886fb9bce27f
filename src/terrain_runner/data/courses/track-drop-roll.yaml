# The course of the drop-roll skill's reference (skills/drop-roll/recipe.yaml):
# the runner starts on a 0.9 m platform whose edge is where the reference's
# right foot leaves it (its toe, at x = 1.414 m in its last contact on top,
# measured by terrain_runner.motion.authoring.drop_splice as
# meta["drop_splice"]["edge_x"]; the edge is 6 mm beyond it), and lands on the
# floor. 0.9 m is the drop the recipe splices in (the low end of the paper's
# drop-roll range, Table 1: 0.9-2.0 m): see the recipe for why not 1.5 m.
# The platform runs from the course start (x = -3 m) to the edge.
# tests/test_skill_recipes.py checks that the clip and this file agree.
# Lengths in metres.
name: track-drop-roll
description: Start on a platform that drops 0.9 m at x = 1.42 m, where the drop-roll reference leaves it
start_height: 0.9
length: 20.0
width: 4.0
obstacles:
  - type: ledge
    x: 1.42
    height: 0.9
    depth: 4.42
    width: 4.0
