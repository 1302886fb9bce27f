# The run skill: the DeepMimic run loop (a 0.8 s, two-step cycle).
# Its second step is a mirror of its first with a seam between them, and its
# CoM jumps sideways at each step; we rebuild it as a left/right symmetric
# cycle from its first step, smooth the CoM sway, start it in mid-flight
# (frame 8, where the velocity is well defined) and track three cycles.
skill: run
clip: deepmimic/humanoid3d_run.txt
edits:
  - symmetric_cycle: {}
  - smooth_lateral_com: {}
  - shift_phase: {frames: 8}
  - looped: {cycles: 3}
course: flat
cyclic: true
samcon:
  n_samples: 1000
  n_saved: 100
  n_passes: 6
  recenter: restart
  sigma: 0.4
  sigma_scale: {chest: 0.5, right_shoulder: 0.5, left_shoulder: 0.5}
  lookahead: 1
  cycle_fragments: 8
  closure_weight: 20
  seed: 0
