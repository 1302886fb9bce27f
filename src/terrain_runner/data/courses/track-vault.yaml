# The course of the vault skill's reference (skills/vault/recipe.yaml): the
# speed vault's own box. generated/speed_vault_0.7m_keypoints.npz records it
# (0.7 x 0.4 x 1.6 m); retargeting scales the motion by 0.981 to our 1.70 m
# character, which puts the box centre at x = 4.676, y = 0.491 m and its top
# at 0.687 m in the retargeted clip. The recipe cuts the clip from 0.633 s
# and moves that frame's root (1.211, 0.062) to x = y = 0, so the box centre
# is at (3.465, 0.429); here it is the full 0.7 x 0.4 x 1.6 m box about that
# centre (near face at x = 3.265 m), and the recipe re-pins the left hand
# onto its 0.7 m top (1.3 cm up). tests/test_skill_recipes.py checks that the
# clip and this file agree. Lengths in metres.
name: track-vault
description: One 0.7 m x 0.4 m x 1.6 m vault box at x = 3.265 m, where the vault reference plants its hand
start_height: 0.0
length: 20.0
width: 4.0
obstacles:
  - type: vault
    x: 3.265
    height: 0.7
    depth: 0.4
    width: 1.6
    y: 0.429
