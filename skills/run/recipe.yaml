# The run skill: the DeepMimic run loop (a 0.8 s, two-step cycle).
# Its second step is a mirror of its first with a seam between them, and its
# CoM jumps sideways at each step; we rebuild it as a left/right symmetric
# cycle from its first step, smooth the CoM sway, smooth the CoM height (its
# CoM drops 4 cm in one frame at touch-down, then rises: no simulated body can
# follow that), start it in mid-flight (frame 8, where the velocity is well
# defined) and track three cycles.
skill: run
clip: deepmimic/humanoid3d_run.txt
edits:
  - symmetric_cycle: {}
  - smooth_lateral_com: {}
  - smooth_vertical_com: {harmonics: 4}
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
# Feedback (terrain-runner feedback run): one linear law per control fragment,
# distilled from sampling-based control with two DAgger rounds (method:
# distill); 0 % over 20 cycles from noisy starts, median 1.7 cycles. The CMA-ES
# route (method: cma, the learn settings below) is recorded in
# feedback_checkpoint.npz and feedback_learning.png: median 1.5 cycles.
# The CMA-ES settings: the paper's sets, s = {q_0, c, ċ, d}
# and a = {swing hip, stance hip, waist}, r = 3, acting at fragment starts.
# CMA-ES with noisy starts in every generation, a curriculum on the noise
# (0.4 of the test's at the 2-cycle stage halved the median cost after 60
# generations against full noise from the start), full matrix first, then
# factored. Turning costs 10 per rad per cycle: at Eq. 8's default of 2 the
# first policies survived by turning 46 deg a cycle.
feedback:
  control_steps: 50
  method: distill
  distill: {starts: 100, samples: 48, lookahead: 2, cycles: 3, ridge: 3.0, dagger_rounds: 2, dagger_cycles: 10, seed: 0}
  learn:
    stages: [2, 5, 10, 20]
    stage_noise: [0.4, 0.7, 1.0, 1.0]
    full_generations: 400
    refine_generations: 100
    popsize: 16
    trials: 8
    sigma0: 0.2
    resample_every: 3
    weights: {turn: 10.0, speed: 2.0}
    seed: 0
