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
# Feedback (terrain-runner feedback run): the run controller is a weak
# linear law plus one step of sampled foresight (docs/feedback.md).
# The law (method: guided): one ridge fit per 0.1 s fragment on the paper's
# sensors s = {q_0, c, ċ, d} and actions a = {swing hip, stance hip, waist},
# refitted over 6 rounds on soft-min labels of 32 Gaussian samples (σ 0.15)
# around the law itself, each scored over its fragment plus 0.3 s with the law
# acting in the look-ahead; the teacher executes the labels. Temperature 0.2 ×
# the samples' cost standard deviation (spread: std): with the range instead,
# the law ran 1.4 cycles alone and foresight around it 8.5 of 20 (N = 8).
# Foresight: at every fragment, the law's action and 7 Gaussian offsets of it
# (σ 0.1 rad), each simulated over the fragment plus 0.3 s, the cheapest applied.
feedback:
  control_steps: 50
  method: guided
  symmetric: true
  guided: {rounds: 6, starts: 24, fragments: 40, samples: 32, sigma: 0.15, lookahead: 3, temperature: 0.2, spread: std, ridge: 3.0, seed: 0}
  foresight: {samples: 8, sigma: 0.1, lookahead: 3, seed: 0}
# Parameterization (terrain-runner parameterize run): the family over turning
# ϕ per step × speed v (§4.1) on the 0.5 m/s × 2° lattice of the box
# [−6°, 6°] × [2, 5] m/s; z = (a_r, a_l, γ, α, β): the paper's 20 numbers and the
# stride scale γ (α stays 1 with stride bases).
# A CMA candidate is scored by Eq. 8 on 4 fresh noisy starts over 3 cycles
# under the run's foresight; a sample is confirmed on 12 fresh starts over 6 cycles.
parameterize:
  trials: 4
  cycles: 3
  validation_trials: 12
  validation_cycles: 6
  popsize: 8
  max_generations: 10
  check_every: 5
  # the step rate follows f* (Eq. 8): speed comes from the stride as much as the cadence
  weights: {frequency: 10.0}
  # z's stride scale γ: the run tracked again at 0.67, 1.1 and 1.2 times its stride
  # (references at 2.71, 3.93 and 4.49 m/s), each with its own symmetric law
  strides: [strides/short, strides/long1.1, strides/long]
  # the run law re-learned around each centre (terrain-runner parameterize run
  # --member-laws): 2 DAgger rounds on 24 starts each, labelled by a 32-sample σ 0.2
  # foresight looking 3 fragments ahead, ridge-fitted as a correction of the law
  member_laws: {rounds: 2, starts: 24, fragments: 40, samples: 32, sigma: 0.2, lookahead: 3}
