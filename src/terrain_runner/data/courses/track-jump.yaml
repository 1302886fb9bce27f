# The course of the jump skill's reference (skills/jump/recipe.yaml): one
# step-up whose riser and top are where the retargeted clip
# cmu/127_33_run_over_step.bvh puts its feet, measured from the recipe's clip
# (moved to x = 0 and turned to run along +x). Its right heel first lands on
# the box at x = 2.821 m and its feet rest at 0.304 and 0.313 m (raised
# contacts found by terrain_runner.motion.contacts); the riser is 1 cm behind
# that heel and the top at 0.31 m, onto which the recipe re-pins the feet.
# The step runs to the course end: the clip ends running on its top.
# tests/test_skill_recipes.py checks that the clip and this file agree.
# Lengths in metres.
name: track-jump
description: One 0.31 m step-up at x = 2.81 m, where the jump reference's right foot lands
start_height: 0.0
length: 20.0
width: 4.0
obstacles:
  - type: step
    x: 2.81
    height: 0.31
    width: 4.0
