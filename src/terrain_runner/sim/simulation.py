"""A thin, typed layer over MuJoCo for our humanoid.

* full-physics state get/set (``mjSTATE_FULLPHYSICS``, warm-start zeroed on
  set, so that a state restored anywhere replays identically);
* PD targets from joint rotations (:func:`pd_targets`);
* contact queries (:func:`contacts`, :func:`bodies_in_contact`);
* blow-up detection (:func:`is_blown_up`).

Controllers map (state, phase) to PD targets and keep no state of their own;
this module only simulates.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.errors import SimulationError
from terrain_runner.motion import quat

#: The state a rollout starts from and returns: time, qpos, qvel, act, ...
STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS
#: A root speed (m/s) or joint speed (rad/s) beyond which a state has exploded.
BLOWUP_QVEL = 200.0
#: A position (m) beyond which a state has left the world.
BLOWUP_QPOS = 1.0e4

_UNSTABLE = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
)
_BALLS = [j for j in skeleton.JOINTS if j.kind == skeleton.BALL]
_HINGES = [j for j in skeleton.JOINTS if j.kind == skeleton.HINGE]


def state_size(model: mujoco.MjModel) -> int:
    return mujoco.mj_stateSize(model, STATE_SPEC)


def get_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The full physics state ``(nstate,)`` of ``data``."""
    s = np.empty(state_size(model))
    mujoco.mj_getState(model, data, s, STATE_SPEC)
    return s


def set_state(model: mujoco.MjModel, data: mujoco.MjData, state: np.ndarray) -> None:
    """Restore a full physics state and zero the solver warm-start.

    Zeroing the warm-start makes the next step depend on the state alone, so
    a state saved in one ``MjData`` replays bit-for-bit in another.
    """
    mujoco.mj_setState(model, data, np.asarray(state, float), STATE_SPEC)
    data.qacc_warmstart[:] = 0.0
    mujoco.mj_forward(model, data)


def make_state(
    model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray | None = None, *, time: float = 0.0
) -> np.ndarray:
    """A full physics state from generalized positions and velocities."""
    d = mujoco.MjData(model)
    d.qpos[:] = qpos
    if qvel is not None:
        d.qvel[:] = qvel
    d.time = time
    return get_state(model, d)


def split_state(
    model: mujoco.MjModel, states: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(..., nstate)`` full-physics states -> (time, qpos, qvel)."""
    s = np.asarray(states)
    t = s[..., 0]
    qpos = s[..., 1 : 1 + model.nq]
    qvel = s[..., 1 + model.nq : 1 + model.nq + model.nv]
    return t, qpos, qvel


def pd_targets(
    qpos: np.ndarray, qvel: np.ndarray | None = None, *, kd_ratio: float = 0.1
) -> np.ndarray:
    """PD targets ``(..., nu)`` that hold the pose ``qpos`` (and track ``qvel``).

    A ball joint's target is the rotation vector of its quaternion, a hinge's
    its angle. MuJoCo's position servo is ``kp (u - q) - kd q̇``; with
    ``u = q̃ + (kd/kp) q̃̇`` it becomes a true PD on both position and velocity
    error, ``kp (q̃ - q) + kd (q̃̇ - q̇)``, which removes the ~0.1 s lag of
    plain pose targets (``../shared/design/ALGORITHMS.md``, "PD lag").

    Args:
      qpos: ``(..., nq)`` generalized positions.
      qvel: optional ``(..., nv)`` generalized velocities of the same pose.
      kd_ratio: kd/kp of the servos (``HumanoidConfig.kd_ratio``).
    """
    q = np.asarray(qpos, float)
    u = np.empty(q.shape[:-1] + (skeleton.NU,))
    for j in _BALLS:
        u[..., j.ctrl_adr : j.ctrl_adr + 3] = quat.to_rotvec(q[..., j.qpos_adr : j.qpos_adr + 4])
    for j in _HINGES:
        u[..., j.ctrl_adr] = q[..., j.qpos_adr]
    if qvel is not None:
        u += kd_ratio * np.asarray(qvel, float)[..., 6:]
    return u


def joint_rotations(ctrl: np.ndarray) -> np.ndarray:
    """Inverse of :func:`pd_targets` without velocity: ``(..., nu)`` -> joint part of qpos.

    Returns ``(..., nq - 7)``: each ball joint's quaternion and each hinge angle.
    """
    u = np.asarray(ctrl, float)
    q = np.empty(u.shape[:-1] + (skeleton.NQ - 7,))
    for j in _BALLS:
        q[..., j.qpos_adr - 7 : j.qpos_adr - 3] = quat.from_rotvec(
            u[..., j.ctrl_adr : j.ctrl_adr + 3]
        )
    for j in _HINGES:
        q[..., j.qpos_adr - 7] = u[..., j.ctrl_adr]
    return q


def is_blown_up(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """True where a state is NaN or has exploded (speeds beyond any human's)."""
    qpos = np.asarray(qpos)
    qvel = np.asarray(qvel)
    bad = ~np.isfinite(qpos).all(-1) | ~np.isfinite(qvel).all(-1)
    with np.errstate(invalid="ignore"):
        bad |= np.abs(np.nan_to_num(qvel, nan=0.0)).max(-1) > BLOWUP_QVEL
        bad |= np.abs(np.nan_to_num(qpos, nan=0.0)).max(-1) > BLOWUP_QPOS
    return bad


@dataclass(frozen=True)
class Contact:
    """One contact between a character body and the world."""

    body: str  # character body name
    other: str  # the world geom touched ("floor", "obstacle_0_vault", ...)
    pos: np.ndarray  # (3,) world contact point (m)
    force: float  # normal force (N)


def contacts(model: mujoco.MjModel, data: mujoco.MjData) -> list[Contact]:
    """Every contact of the character with the world, after ``mj_forward``/``mj_step``."""
    out = []
    f6 = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        if b1 == 0 and b2 != 0:
            body, other = b2, c.geom1
        elif b2 == 0 and b1 != 0:
            body, other = b1, c.geom2
        else:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        out.append(
            Contact(
                body=model.body(body).name,
                other=model.geom(other).name,
                pos=np.array(c.pos),
                force=float(f6[0]),
            )
        )
    return out


def bodies_in_contact(model: mujoco.MjModel, data: mujoco.MjData) -> set[str]:
    """Names of character bodies that touch the world."""
    return {c.body for c in contacts(model, data)}


class Simulation:
    """One simulated character: an ``MjModel``, an ``MjData`` and helpers.

    ``step`` applies PD targets and advances ``nstep`` physics steps; it
    raises :class:`~terrain_runner.errors.SimulationError` when the state
    blows up, rather than returning garbage.
    """

    def __init__(self, model: mujoco.MjModel, *, data: mujoco.MjData | None = None):
        self.model = model
        self.data = data if data is not None else mujoco.MjData(model)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def get_state(self) -> np.ndarray:
        return get_state(self.model, self.data)

    def set_state(self, state: np.ndarray) -> None:
        set_state(self.model, self.data, state)

    def reset(self, qpos: np.ndarray, qvel: np.ndarray | None = None, *, time: float = 0.0) -> None:
        """Start from a pose (and velocity), warm-start zeroed."""
        self.set_state(make_state(self.model, qpos, qvel, time=time))

    def step(self, ctrl: np.ndarray, nstep: int = 1) -> None:
        """Hold PD targets ``ctrl`` (nu,) for ``nstep`` physics steps."""
        self.data.ctrl[:] = ctrl
        before = self._instability_warnings()
        for _ in range(nstep):
            mujoco.mj_step(self.model, self.data)
        # MuJoCo resets a state it finds unstable and counts a warning
        if is_blown_up(self.data.qpos, self.data.qvel) or self._instability_warnings() > before:
            raise SimulationError(f"simulation blew up at t = {self.data.time:.3f} s")

    def _instability_warnings(self) -> int:
        w = self.data.warning
        return sum(int(w[i].number) for i in _UNSTABLE)

    def contacts(self) -> list[Contact]:
        return contacts(self.model, self.data)

    def bodies_in_contact(self) -> set[str]:
        return bodies_in_contact(self.model, self.data)

    def sensor(self, name: str) -> np.ndarray:
        return np.array(self.data.sensor(name).data)


def perturb_rows(
    model: mujoco.MjModel,
    states: np.ndarray,
    rng: np.random.Generator,
    *,
    joint_sigma: float,
    root_vel_sigma: float,
    keep_lowest_point: bool = True,
) -> np.ndarray:
    """Full-physics states ``(n, nstate)`` with start-state noise, each row its own draw.

    Every joint rotation gets a random rotation of ``joint_sigma`` rad per axis
    (hinges: an added angle); the root linear velocity gets ``root_vel_sigma``
    m/s per axis. With ``keep_lowest_point`` each root is then moved up or
    down so that the lowest sole point keeps its height: a stance foot neither
    sinks into the ground (a 0.05 rad hip error moves it by about 4 cm, which
    the contact solver would answer with a kick) nor floats above it.
    """
    from terrain_runner.character import skeleton
    from terrain_runner.motion import quat

    out = np.array(states, float)
    n = len(out)
    qpos = out[:, 1 : 1 + model.nq]
    qvel = out[:, 1 + model.nq :]
    before = np.array(qpos)
    for j in skeleton.JOINTS:
        a = j.qpos_adr
        if j.kind == skeleton.BALL:
            dq = quat.from_rotvec(rng.normal(0, joint_sigma, (n, 3)))
            qpos[:, a : a + 4] = quat.mul(qpos[:, a : a + 4], dq)
        else:
            qpos[:, a] += rng.normal(0, joint_sigma, n)
    qvel[:, 0:3] += rng.normal(0, root_vel_sigma, (n, 3))
    if keep_lowest_point:
        ids = [model.site(s).id for s in ("right_toe", "right_heel", "left_toe", "left_heel")]
        d = mujoco.MjData(model)

        def lowest(q):
            d.qpos[:] = q
            mujoco.mj_kinematics(model, d)
            return d.site_xpos[ids, 2].min()

        for i in range(n):
            qpos[i, 2] += lowest(before[i]) - lowest(qpos[i])
    return out
