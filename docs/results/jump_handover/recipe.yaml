# The jump skill: a running jump up onto a step (paper §3, "jumping").
# Source: CMU subject 127 trial 33, a run at 2.3-3 m/s up onto a box about
# 0.3 m high (retargeted by IK with the feet pinned; 60 fps). We keep the
# run-up and the first two steps on the box, and cut before the subject steps
# down again (0-1.267 s: right foot on the box from 0.83 s, left from 1.13 s);
# the clip ends in the left stance on the box with the right leg swinging
# forward. It is then moved to x = 0 and turned so that its run-up (to the
# right foot's landing at 0.83 s) runs along +x, perpendicular to the riser
# (paper §6). The course track-jump has its step where the clip's feet are
# (riser 1 cm behind the first heel on the box, top 0.31 m); the feet are
# re-pinned onto that top and the floor.
skill: jump
clip: cmu/127_33_run_over_step.bvh
edits:
  - cut: {start: 0.0, stop: 1.267}
  - face_course: {until: 0.83}
  - pin_to_course: {course: track-jump}
course: track-jump
cyclic: false
# The reference starts where the run hands over (paper §5's second round): the run
# family's state at (0°, 3.0 m/s) at the left step that begins the clip's first
# stance, the medoid of 16 noisy runs after 3 cycles, carried onto the clip's left foot
start: {source: run, speed: 3.0, turn: 0.0, stance: left, cycles: 3, starts: 16, pick: medoid, seed: 0}
samcon:
  n_samples: 2000
  n_saved: 200
  n_passes: 4
  recenter: restart
  lookahead: 1
  seed: 0
# Feedback (terrain-runner feedback jump): the run's sets plus the swing foot
# relative to the root (§3), acting at fragment starts. One linear law per
# control fragment, distilled from sampling-based control (feedback/distill.py),
# then 12 DAgger rounds (the policy's own states labelled by the sampler; the
# labels are in distill_checkpoint.npz, so more rounds resume): 75 % → 96 %
# from noisy starts (200 trials) against 3.5 % open loop. One law for the
# whole jump, learned by CMA-ES (method: cma, the settings in learn), reached 5 %.
feedback:
  control_steps: 50
  method: distill
  distill: {starts: 160, samples: 48, lookahead: 2, ridge: 3.0, dagger_rounds: 12, seed: 0}
  learn:
    stages: [1]
    full_generations: 80
    refine_generations: 30
    popsize: 16
    trials: 8
    sigma0: 0.2
    resample_every: 2
    seed: 0
  # The controller (ALGORITHMS.md §1): the law plus one step of sampled foresight,
  # 8 candidates (σ 0.1 rad) scored over the fragment and 3 more; the law's own
  # action is applied unsampled when its look-ahead costs < 2.0. On 40 noisy starts
  # (seed 7, scripts/feedback/clearing_foresight_sweep.py): 40/40 against 39/40 for
  # the law alone, sampling in 24 % of fragments (10 simulations a step).
  foresight: {samples: 8, sigma: 0.1, lookahead: 3, accept: 2.0, seed: 0}
# Parameterization (terrain-runner parameterize jump): a family over step
# height h (§4.2), z_h = (â_h at 2 knots, α, β, Δu, Δv) plus offsets on the
# stance knee, swing knee and stance ankle (the paper adds the stance knee and
# shoulder for high vaults, §4.2.1): without them continuation reached
# 0.47 m (h ≥ 0.485 failed at 89 %, 67 % after 40 CMA generations).
# Samples from 0.55 m up were judged as the skill runs, the law under the
# foresight above (validate_under_controller; the walk to 0.5475 m was judged by
# the law alone, then went on with terrain-runner parameterize jump --extend).
parameterize:
  extra_actions: [stance_knee, swing_knee, stance_ankle]
  popsize: 14
  max_generations: 50
  validate_under_controller: true
compose:
  # transIn by CMA-ES (terrain-runner compose jump): 12 perturbed running states a
  # candidate, each placed 0.4 m (sigma) off the planner's spot, 20 generations of 10
  in:
    problem: {starts: 12, placement_sigma: 0.4}
    generations: 20
  # transOut (terrain-runner compose jump --phase out): 16 clearing ends a candidate
  out:
    problem: {starts: 16}
