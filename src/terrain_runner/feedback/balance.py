"""SIMBICON-style balance around the tracked run: the paper's transOut controller (§5.2).

After an obstacle the paper regains balance with a SIMBICON-style running
controller, δa = S·δs (§5.2, transOut), before it switches back to the affine
run law. This module is that balance on our tracked run reference ã. It
moves the character only through its own PD targets (no external forces).
Every :data:`CONTROL_STEPS` physics steps (10 ms) it reads the state and
turns, against the reference at the same step:

1. **virtual trunk** (stance hip): the stance hip's target is turned by the
   pelvis's orientation error ``r`` (rotation vector, pelvis frame, current to
   desired), gains ``k_roll, k_pitch, k_yaw`` per axis. The stance thigh is
   held by the ground, so turning the hip turns the pelvis;
2. **swing hip in the world**: the swing hip's target is taken relative to
   the reference pelvis rather than the actual one (``k_swing`` of ``r``),
   plus foot placement about the world axes, SIMBICON's
   θ = θ_0 + c_d·d + c_v·v (Yin, Loken and van de Panne 2007), with d the CoM
   relative to the stance foot and v the CoM velocity, both as deviations from
   the reference, sagittal (``cd_x, cv_x``) and coronal (``cd_y, cv_y``) apart;
3. the chest turned by ``k_chest`` of ``r``; a forward lean of the desired
   pelvis by ``lean_v`` per m/s of forward-velocity error;
4. the stance knee from the CoM height and vertical-velocity errors, and the
   stance ankle from the forward, sideways and vertical velocity errors and
   the height error.

The offset is held between actions while ã changes at every step. The CoM,
its velocity and the feet are compared with the reference step they belong
to: after ``mj_step`` MuJoCo's derived quantities describe the state before
the step, one step behind ``qpos`` (``t_kinematics`` of
:func:`balance_offsets`). From the reference's own start the balance
therefore acts by round-off only.

The foot-placement part is the paper's linear transOut form exactly: see
:func:`transout_matrix`, which gives it as the 2 × 6 matrix S on
s = (planar ċ, d_stance, d_swing). The whole balance is not linear in s: it
also senses the pelvis orientation and acts on the stance hip, chest, knee
and ankle, and it composes rotations rather than adding angles.

The gains were learned by CMA-ES (``scripts/feedback/trunk_cma.py``); the
committed ones are ``scripts/feedback/results/trunk_cma_v2.json``. Measured
with ``python scripts/feedback/trunk_run.py 100 NOISE scripts/feedback/results/trunk_cma_v2.json``:
median 3.04 / 4.82 / 5.93 cycles at full / half / a tenth of the harness's
noise, against 1.34 / 1.53 / 1.83 open loop (docs/feedback.md, "A consistent
loop").

Variants measured and not kept (docs/feedback.md, "The run, fifth session";
the script with their switches is ``git show 65c3cab:scripts/feedback/trunk_run.py``):

* the first loop (``LEGACY=1``): the whole target, ã too, held between
  actions, CoM and feet compared with the reference one step ahead, CoM
  velocity by differences. It acted on a zero state error;
* CoM velocity by differences instead of MuJoCo's ``mj_subtreeVel``
  (``EXACTV=0``);
* d and v in the frame turned by the heading error (``FACING=1``: 2.0 mean
  cycles at half noise against 3.2);
* the cycle's end-start mismatch spread over the cycle (``SEAM=1``: 3.3
  median at a tenth of the noise against 4.1);
* the clock reset at touch-downs (``SYNC=1``: 1.6 at half noise against 3.1);
* acting every 2, 4 or 20 ms instead of every 10 ms (``CONTROL``: 2.1, 3.4,
  3.4 against 4.1 at a tenth of the noise).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np
from scipy.spatial.transform import Rotation

from terrain_runner.character import skeleton
from terrain_runner.feedback.closedloop import FeedbackReference
from terrain_runner.sim.features import contact_sensor_slice
from terrain_runner.sim.simulation import STATE_SPEC, split_state

#: Physics steps between actions (10 ms at the 2 ms step).
CONTROL_STEPS = 5
#: Physics steps between fall checks.
CHECK_STEPS = 10
#: A root below this height (m) has fallen.
FALL_HEIGHT = 0.5

_J = skeleton.JOINT_BY_NAME
_HIP = np.array([_J["right_hip"].ctrl_adr, _J["left_hip"].ctrl_adr])
_KNEE = np.array([_J["right_knee"].ctrl_adr, _J["left_knee"].ctrl_adr])
_ANKLE = np.array([_J["right_ankle"].ctrl_adr, _J["left_ankle"].ctrl_adr])
_CHEST = _J["chest"].ctrl_adr + np.arange(3)
_XYZ = np.arange(3)
_WXYZ_TO_XYZW = [1, 2, 3, 0]


@dataclass(frozen=True)
class BalanceGains:
    """The balance's gains (rad per rad, rad per m, rad per m/s).

    The order of the fields is the order of the CMA-ES vectors in
    ``scripts/feedback/results/trunk_cma_*.json`` (:meth:`from_vector`).

    Attributes:
      k_roll, k_pitch, k_yaw: virtual trunk, the stance hip turned by the
        pelvis error about the pelvis's x, y, z.
      k_swing: the swing hip turned by the pelvis error (1 holds it in the
        reference pelvis frame).
      cd_x, cv_x: sagittal foot placement from the CoM offset over the stance
        foot and the CoM velocity (world x, forward).
      cd_y, cv_y: coronal foot placement (world y).
      k_chest: the chest turned by the pelvis error.
      lean_v: forward lean of the desired pelvis per m/s of forward-velocity error.
      knee_z, knee_vz: the stance knee from the CoM height and vertical-velocity errors.
      ankle_vx, ankle_vy: the stance ankle from the forward and sideways velocity errors.
      ankle_z, ankle_vz: the stance ankle's pitch from the height and vertical-velocity errors.
    """

    k_roll: float = 0.0
    k_pitch: float = 0.0
    k_yaw: float = 0.0
    k_swing: float = 0.0
    cd_x: float = 0.0
    cv_x: float = 0.0
    cd_y: float = 0.0
    cv_y: float = 0.0
    k_chest: float = 0.0
    lean_v: float = 0.0
    knee_z: float = 0.0
    knee_vz: float = 0.0
    ankle_vx: float = 0.0
    ankle_vy: float = 0.0
    ankle_z: float = 0.0
    ankle_vz: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"balance gain {f.name} must be a finite number, got {v!r}")
            object.__setattr__(self, f.name, float(v))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> BalanceGains:
        unknown = sorted(set(d) - set(cls.names()))
        if unknown:
            raise ValueError(f"unknown balance gains {unknown}; known: {', '.join(cls.names())}")
        return cls(**d)

    def to_vector(self) -> np.ndarray:
        """``(16,)`` in field order."""
        return np.array([getattr(self, n) for n in self.names()])

    @classmethod
    def from_vector(cls, v) -> BalanceGains:
        """From a CMA-ES vector in field order; missing trailing gains are 0."""
        v = [float(x) for x in np.asarray(v, float).ravel()]
        if len(v) > len(cls.names()):
            raise ValueError(f"at most {len(cls.names())} balance gains, got {len(v)}")
        return cls(*v)


@dataclass(frozen=True)
class BalanceReference:
    """What the balance compares against, at every physics step of the cycle.

    T = K·F steps; rows ``T`` of the per-state arrays are the cycle's end.

    Attributes:
      ctrl: ``(T, nu)`` open-loop PD targets ã.
      pelvis_quat: ``(T + 1, 4)`` pelvis orientation (qpos, w x y z).
      com: ``(T + 1, 3)`` whole-body CoM (m).
      com_vel: ``(T + 1, 3)`` CoM velocity (m/s, ``mj_subtreeVel``).
      feet: ``(T + 1, 2, 3)`` right and left foot body positions (m).
      stance: ``(T,)`` stance foot of each step (0 right, 1 left).
      fragment_steps: F, physics steps per control fragment.
      dt: physics step (s).
    """

    ctrl: np.ndarray
    pelvis_quat: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    feet: np.ndarray
    stance: np.ndarray
    fragment_steps: int
    dt: float

    @property
    def T(self) -> int:
        return len(self.ctrl)


def balance_reference(model: mujoco.MjModel, ref: FeedbackReference) -> BalanceReference:
    """Precompute the reference quantities of a cyclic run reference, once."""
    if not ref.cyclic:
        raise ValueError("the balance needs a cyclic (run) reference")
    T = ref.K * ref.F
    pelvis = model.body(skeleton.ROOT_BODY).id
    feet = [model.body(b).id for b in skeleton.FOOT_BODIES]
    d = mujoco.MjData(model)
    com = np.empty((T + 1, 3))
    com_vel = np.empty((T + 1, 3))
    foot = np.empty((T + 1, 2, 3))
    for t in range(T + 1):
        mujoco.mj_setState(model, d, ref.states[t], STATE_SPEC)
        mujoco.mj_forward(model, d)
        mujoco.mj_subtreeVel(model, d)
        com[t] = d.subtree_com[pelvis]
        com_vel[t] = d.subtree_linvel[pelvis]
        foot[t] = d.xpos[feet]
    _, qpos, _ = split_state(model, ref.states[: T + 1])
    return BalanceReference(
        ctrl=ref.ctrl.reshape(T, -1).copy(),
        pelvis_quat=qpos[:, 3:7].copy(),
        com=com,
        com_vel=com_vel,
        feet=foot,
        stance=np.repeat(ref.stance, ref.F),
        fragment_steps=ref.F,
        dt=ref.dt,
    )


@dataclass(frozen=True)
class BalanceState:
    """What the balance senses, for B characters.

    Attributes:
      pelvis_quat: ``(B, 4)`` pelvis orientation (qpos, w x y z).
      com: ``(B, 3)`` whole-body CoM (m).
      com_vel: ``(B, 3)`` CoM velocity (m/s).
      feet: ``(B, 2, 3)`` right and left foot body positions (m).
    """

    pelvis_quat: np.ndarray
    com: np.ndarray
    com_vel: np.ndarray
    feet: np.ndarray


def _turn(u, rows, cols, pre: np.ndarray) -> None:
    """``u[rows, cols] ← pre · u[rows, cols]``, rotations as rotation vectors, in place.

    Rows whose ``pre`` is exactly zero keep their target bit for bit, instead
    of a quaternion round trip.
    """
    act = np.flatnonzero(pre.any(axis=1))
    if len(act) == 0:
        return
    rr, cc = rows[act, None], cols[act]
    turned = Rotation.from_rotvec(pre[act]) * Rotation.from_rotvec(u[rr, cc])
    u[rr, cc] = turned.as_rotvec()


def balance_offsets(
    gains: BalanceGains,
    reference: BalanceReference,
    state: BalanceState,
    t,
    *,
    t_kinematics=None,
) -> np.ndarray:
    """The balance's PD-target offsets δa for B characters at reference step ``t``.

    Args:
      gains: the balance's gains.
      reference: :func:`balance_reference`.
      state: what the characters sense now.
      t: reference step (``int`` or ``(B,)``) the targets are for, in ``[0, T)``.
      t_kinematics: reference step the CoM, CoM velocity and feet of ``state``
        belong to (default ``t``); ``t - 1`` after an ``mj_step``, whose derived
        quantities describe the state before it.

    Returns:
      ``(B, nu)`` offsets to add to ã[t] (rad); exactly 0 for zero gains.
    """
    g, ref = gains, reference
    B = len(state.pelvis_quat)
    rows = np.arange(B)
    t = np.broadcast_to(np.asarray(t, int), (B,))
    tk = t if t_kinematics is None else np.broadcast_to(np.asarray(t_kinematics, int), (B,))
    u = ref.ctrl[t].copy()
    st = ref.stance[t]
    sw = 1 - st

    # Deviations from the reference: CoM over the stance foot, CoM velocity, height.
    dd = (state.com - state.feet[rows, st]) - (ref.com[tk] - ref.feet[tk, st])
    dv = state.com_vel - ref.com_vel[tk]
    dz = state.com[:, 2] - ref.com[tk, 2]

    # The pelvis error r: current to desired (the reference, leaning with δv_x), pelvis frame.
    q_p = Rotation.from_quat(state.pelvis_quat[:, _WXYZ_TO_XYZW])
    lean = np.zeros((B, 3))
    lean[:, 1] = g.lean_v * dv[:, 0]
    q_des = Rotation.from_rotvec(lean) * Rotation.from_quat(ref.pelvis_quat[t][:, _WXYZ_TO_XYZW])
    r = (q_p.inv() * q_des).as_rotvec()

    # Virtual trunk: the stance hip turned by the pelvis error.
    k_trunk = np.array([g.k_roll, g.k_pitch, g.k_yaw])
    _turn(u, rows, _HIP[st][:, None] + _XYZ, -k_trunk * r)

    # Swing hip: in the reference pelvis frame, plus foot placement about the
    # world axes, θ = c_d·δd + c_v·δv (SIMBICON).
    phi = np.zeros((B, 3))
    phi[:, 0] = g.cd_y * dd[:, 1] + g.cv_y * dv[:, 1]
    phi[:, 1] = -(g.cd_x * dd[:, 0] + g.cv_x * dv[:, 0])
    k_r = g.k_swing * r
    act = np.flatnonzero(phi.any(axis=1) | k_r.any(axis=1))
    if len(act):
        qa = q_p[act]
        world = Rotation.from_rotvec(phi[act]) * qa * Rotation.from_rotvec(k_r[act])
        cols = _HIP[sw[act]][:, None] + _XYZ
        u[act[:, None], cols] = (
            qa.inv() * world * Rotation.from_rotvec(u[act[:, None], cols])
        ).as_rotvec()

    # Chest against the pelvis error.
    _turn(u, rows, np.broadcast_to(_CHEST, (B, 3)), g.k_chest * r)

    # Stance knee and ankle from the height and velocity errors.
    u[rows, _KNEE[st]] += g.knee_z * dz + g.knee_vz * dv[:, 2]
    u[rows, _ANKLE[st]] += g.ankle_vy * dv[:, 1]
    u[rows, _ANKLE[st] + 1] += g.ankle_vx * dv[:, 0] + g.ankle_z * dz + g.ankle_vz * dv[:, 2]
    return u - ref.ctrl[t]


def transout_matrix(gains: BalanceGains) -> np.ndarray:
    """The balance's foot placement as the paper's transOut law δa = S·δs (§5.2).

    s = (ċ_x, ċ_y, d_st,x, d_st,y, d_sw,x, d_sw,y): the planar CoM velocity
    and the planar vectors from the CoM to the stance and swing feet (m/s, m);
    a = (a_x, a_y): the swing hip's rotation about the world's horizontal axes
    (rad), the paper's q_x, q_z in its y-up world. SIMBICON places the foot
    from the stance side only, so the d_sw columns are zero; a learned S may
    fill them. To first order this is the ``phi`` of :func:`balance_offsets`
    (which composes it as a world rotation with the swing hip's target).

    Returns:
      ``(2, 6)`` S.
    """
    g = gains
    # d_st = foot - CoM is minus the CoM offset over the stance foot that SIMBICON's d is.
    return np.array(
        [
            [0.0, g.cv_y, 0.0, -g.cd_y, 0.0, 0.0],
            [-g.cv_x, 0.0, g.cd_x, 0.0, 0.0, 0.0],
        ]
    )


def simulate_balance(
    model: mujoco.MjModel,
    reference: BalanceReference,
    gains: BalanceGains,
    start_states: np.ndarray,
    n_fragments: int,
    *,
    nthread: int = 1,
    return_steps: bool = False,
):
    """Run B characters under the balance from the reference's step 0 for G fragments.

    All characters advance together in one ``mujoco.batch.Batch``, whose
    results equal a plain ``mj_step`` loop bit for bit. The state, solver
    warm start included, carries over between actions (``BatchRollout``
    would zero the warm start at every call). Fallen characters drop out.
    A fall is checked every :data:`CHECK_STEPS` steps: the root below
    :data:`FALL_HEIGHT`, or a body other than a foot touching anything. A
    simulation that MuJoCo flags as unstable counts as a fall.

    Args:
      model: the run's scene model.
      reference: :func:`balance_reference`.
      gains: the balance's gains.
      start_states: ``(B, nstate)`` full-physics states at the reference's step 0.
      n_fragments: G, fragments of ``reference.fragment_steps`` steps to run.
      nthread: threads of the batch.
      return_steps: also return the per-step states.

    Returns:
      ``fall``: ``(B,)`` physics steps run up to and including the step where
      the fall was seen, or -1 for a character that ran all G fragments.
      Cycles survived are ``where(fall < 0, G·F, fall) / T``
      (:func:`cycles_survived`). With ``return_steps``, ``(fall, steps)``:
      ``steps["qpos"]`` ``(B, G·F, nq)`` and ``steps["qvel"]`` ``(B, G·F, nv)``
      after each step, NaN after the action in which a character fell.
    """
    ref = reference
    s0 = np.atleast_2d(np.asarray(start_states, float))
    B, T, c = len(s0), ref.T, CONTROL_STEPS
    n_steps = int(n_fragments) * ref.fragment_steps
    if n_steps % c:
        raise ValueError(f"{n_steps} steps are not a whole number of {c}-step actions")
    pelvis = model.body(skeleton.ROOT_BODY).id
    feet = [model.body(b).id for b in skeleton.FOOT_BODIES]
    cs = contact_sensor_slice(model)
    bad_cols = np.arange(cs.start, cs.stop)[
        [b not in skeleton.FOOT_BODIES for b in skeleton.BODY_NAMES]
    ]

    # Load the start states (time, qpos, qvel; warm start, controls and forces
    # zero) and compute their kinematics.
    batch = mujoco.batch.Batch(model, nsim=B, nthread=nthread)
    qpos = batch.bind("qpos")
    com, com_vel, xpos = batch.bind("subtree_com"), batch.bind("subtree_linvel"), batch.bind("xpos")
    batch.state[:] = 0.0
    t0, q0, v0 = split_state(model, s0)
    batch.bind("time")[:] = t0
    qpos[:] = q0
    batch.bind("qvel")[:] = v0
    batch.forward()

    fall = np.full(B, -1)
    alive = np.ones(B, bool)
    warned_before = batch.warning[:, :, 1].sum(axis=1)
    record = ("qpos", "sensordata") + (("qvel",) if return_steps else ())
    if return_steps:
        steps = {
            "qpos": np.full((B, n_steps, model.nq), np.nan),
            "qvel": np.full((B, n_steps, model.nv), np.nan),
        }
    for step in range(0, n_steps, c):
        ids = np.flatnonzero(alive)
        if len(ids) == 0:
            break
        # Act: the offset for this step, held over the next c steps under the changing ã.
        t = step % T
        sense = BalanceState(
            pelvis_quat=qpos[ids, 3:7].copy(),
            com=com[ids, pelvis].copy(),
            com_vel=com_vel[ids, pelvis].copy(),
            feet=xpos[ids][:, feet].copy(),
        )
        delta = balance_offsets(gains, ref, sense, t, t_kinematics=t if step == 0 else (t - 1) % T)
        ctrl = ref.ctrl[(step + np.arange(c)) % T][None] + delta[:, None, :]
        rec = batch.rollout(c, control=ctrl, record=record, ids=ids)
        if return_steps:
            for key in steps:
                steps[key][ids, step : step + c] = rec[key]

        # Falls: at each check step, the root's height after it and the
        # contacts before its integration (MuJoCo's sensors).
        down = np.zeros(len(ids), bool)
        seen = np.full(len(ids), -1)
        for k in range(c):
            if (step + k) % CHECK_STEPS:
                continue
            now = (rec["qpos"][:, k, 2] < FALL_HEIGHT) | (
                rec["sensordata"][:, k, bad_cols] > 0
            ).any(axis=1)
            seen = np.where(now & ~down, step + k + 1, seen)
            down |= now
        warned = batch.warning[ids, :, 1].sum(axis=1) > warned_before[ids]
        seen = np.where(warned & ~down, step + c, seen)
        down |= warned
        fall[ids[down]] = seen[down]
        alive[ids[down]] = False
    return (fall, steps) if return_steps else fall


def cycles_survived(fall: np.ndarray, n_fragments: int, reference: BalanceReference) -> np.ndarray:
    """``(B,)`` cycles of the reference run before the fall (G·F/T for no fall)."""
    n = int(n_fragments) * reference.fragment_steps
    return np.where(np.asarray(fall) < 0, n, fall) / reference.T
