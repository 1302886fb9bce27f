# The drop-roll skill: run off a ledge, drop, land and roll, stand up and run
# on (paper §3, "drop-rolling"). No clip shows it; the reference is spliced
# (terrain_runner.motion.authoring.drop_splice) from one real clip, CMU
# subject 127 trial 24: a run at 2.2-3.4 m/s into a head-first dive and a
# shoulder roll, standing again near 2.0 s and jogging out (retargeted by IK
# with the feet pinned; 60 fps).
# - face_course: moved to x = 0 and turned so that its run-up (to the dive's
#   take-off at 0.53 s) runs along +x, square to the ledge edge.
# - clear_floor: in the roll our character's left thigh, shin and arm sank
#   up to 7.1 cm into the floor (the source's limbs are thinner than our
#   capsules, and retargeting pins only the feet and hands); IK lifts them
#   out (to < 0.1 mm), the feet and hands in contact held where they are.
# - drop_splice: the run-up to the take-off (the right foot leaves the
#   ground at 0.55 s) is lifted onto a 0.9 m ledge; the fall is the clip's
#   own dive, time-warped onto the ballistic flight of the CoM from the
#   take-off (CoM velocity 3.1 m/s forward, 0.6 m/s up) down to the roll's
#   landing state (1.0 s in the clip: the right shoulder meets the floor),
#   0.60 s instead of the clip's 0.45 s; the roll then runs on from there on
#   the floor, moved 0.37 m forward.
# Drop height: the roll lands at 2.4 m/s downwards in the clip, and any drop
# adds to that (0.9 m: 5.3 m/s at the landing, 1.5 m: 6.3 m/s), so we take
# the smallest drop of the paper's range, 0.9 m (Table 1: 0.9-2.0 m), not its
# 1.5 m default. The course track-drop-roll has its edge where the right foot
# leaves the platform; the clip is in that course's frame (it starts at
# z = 0.9 m on the platform; `terrain-runner play --course` lifts a clip by
# the start height, so lower a saved copy by 0.9 m to render it there).
skill: drop-roll
clip: cmu/127_24_run_dive_roll.bvh
edits:
  - face_course: {until: 0.533}
  - clear_floor: {}
  - drop_splice: {drop_height: 0.9, landing: 1.0}
course: track-drop-roll
cyclic: false
# The reference starts where the run hands over (paper §5's second round): the run
# family's state at (0°, 3.0 m/s) at the left step that begins the clip's first
# stance, the medoid of 16 noisy runs after 3 cycles, carried onto the clip's left
# foot and raised onto the ledge
start: {source: run, speed: 3.0, turn: 0.0, stance: left, cycles: 3, starts: 16, pick: medoid, seed: 0}
# SAMCON counts a sample as fallen when its root goes below fall_height
# (default 0.35 m); in the roll the reference's root is down to 0.17 m.
samcon:
  n_samples: 1000
  n_saved: 100
  n_passes: 4
  recenter: restart
  lookahead: 1
  fall_height: 0.08
  seed: 0
# One linear law per control fragment, distilled from sampling-based control
# (method: distill; the CMA settings below are those of method: cma).
# Feedback (terrain-runner feedback drop-roll): four phases detected from the
# rollout (lift-off; both feet down; CoM past the kneeling leg; standing up),
# the run's sets with both feet in phases 2 and 3; Eq. 10 with the task check
# (only the feet touch the ground at the end, upright). One linear law per
# control fragment distilled from sampling-based control, then 8 DAgger rounds
# (the policy's own states labelled by the sampler; labels in
# distill_checkpoint.npz, so more rounds resume): 22 % → 38.5 % from noisy
# starts (200 trials), against 1.5 % open loop.
feedback:
  method: distill
  distill: {starts: 80, samples: 32, lookahead: 2, ridge: 3.0, dagger_rounds: 8, seed: 0}
  control_steps: 50
  learn:
    stages: [1]
    full_generations: 60
    refine_generations: 20
    popsize: 16
    trials: 8
    sigma0: 0.2
    resample_every: 2
    seed: 0
  # The controller (ALGORITHMS.md §1): the law plus one step of sampled foresight,
  # 8 candidates (σ 0.1 rad) scored over the fragment and 3 more; the law's own
  # action is applied unsampled when its look-ahead costs < 1.5. On 80 noisy starts
  # (seed 7, scripts/feedback/clearing_foresight_sweep.py): 79/80 against 30/80 for
  # the law alone (always sampling: 79/80 at 31 simulations a step; 4 or 6
  # candidates: 66/80, 76/80), sampling in 59 % of fragments (20 a step).
  foresight: {samples: 8, sigma: 0.1, lookahead: 3, accept: 1.5, seed: 0}
# Parameterization (terrain-runner parameterize drop-roll): a family over drop
# height h (§4.2), z_h = (â_h at 3 knots plus stance and swing knee offsets,
# β, Δu, Δv; no α, as in the paper).
# Samples are judged as the skill runs: the law under the foresight above
# (validate_under_controller), on 40 noisy starts; the CMA search scores by the
# law alone. Under foresight the 0.9 m law alone does 100 / 80 / 55 / 15 % of 20
# starts at 0.9 / 1.2 / 1.5 / 1.8 m (scripts/parameterize/base_foresight_heights.py).
# Steps of 0.1 m, explored over 0.8-2.2 m.
parameterize:
  knots: 3
  extra_actions: [stance_knee, swing_knee]
  popsize: 14
  step: 0.1
  explore: [0.8, 2.2]
  validation_trials: 40
  max_generations: 25
  validate_under_controller: true
compose:
  # transIn by CMA-ES (terrain-runner compose drop-roll): its 2.9 s maneuver makes a
  # generation of 10 candidates x 8 running states about 100 s, so 12 generations
  in:
    generations: 12
  # transOut (terrain-runner compose drop-roll --phase out), second round: the clearing
  # ends of 32 perturbed running states through the learned transIn (from_runs), as the
  # runner meets them; checked on 32 more
  out:
    problem: {starts: 32, from_runs: true}
    validation_starts: 32
