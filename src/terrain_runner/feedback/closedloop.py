"""Closed-loop simulation of a skill: the reference ã plus feedback, many rollouts at once.

The policy acts at fragment boundaries (every 0.1 s): it senses the state,
forms δs = s − s̃ against the reference at the same phase, and holds its
offset δa over the fragment (ALGORITHMS.md §2, "when it acts"). All rollouts
(CMA candidates × noisy trials) advance one fragment per batched call, and
rollouts that have fallen drop out of the batch.

A fall is the root below ``fall_height`` or a body outside ``allowed``
touching the world (the run's rule: only the feet touch the ground).
Pushes are horizontal forces on the pelvis for a set number of steps; they
are the robustness test's, never a help to the controller.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.feedback.policy import FeedbackStructure, delta_ctrl_batch
from terrain_runner.feedback.sensing import StateSensor, mirror_sign, scale_vector, sensor_vector
from terrain_runner.motion import quat
from terrain_runner.sim.features import contact_sensor_slice
from terrain_runner.sim.rollout import BatchRollout
from terrain_runner.sim.simulation import split_state
from terrain_runner.tracking import artifact


@dataclass(frozen=True)
class FeedbackReference:
    """The open-loop reference a policy acts around, per control fragment.

    Attributes:
      ctrl: ``(K, F, nu)`` open-loop PD targets ã.
      states: ``(K * F + 1, nstate)`` simulated reference states s̃ at every
        physics step (the policy may act more often than once a fragment).
      stance: ``(K,)`` stance side of each fragment (0 right, 1 left).
      phase: ``(K,)`` policy phase of each fragment.
      cyclic: the K fragments repeat (the run cycle).
      dt: physics step (s).
      symmetric: the second half cycle is the first's mirror image
        (:func:`symmetrized`): ã here, and the sensed s̃ of any loop built on it.
    """

    ctrl: np.ndarray
    states: np.ndarray
    stance: np.ndarray
    phase: np.ndarray
    cyclic: bool
    dt: float
    symmetric: bool = False

    @property
    def K(self) -> int:
        return len(self.ctrl)

    @property
    def F(self) -> int:
        return self.ctrl.shape[1]

    @property
    def fragment_duration(self) -> float:
        return self.F * self.dt

    @property
    def duration(self) -> float:
        return self.K * self.fragment_duration

    @property
    def start_state(self) -> np.ndarray:
        return self.states[0]


def symmetrized(ref: FeedbackReference) -> FeedbackReference:
    """The run's reference made left/right symmetric over its two half cycles.

    A tracked cycle's halves are mirror images only up to the tracking's own
    noise: its per-fragment laws learned apart then differ, and a right turn
    is not a mirrored left turn (paper §4.1.2 mirrors the control). Here the
    open-loop targets of fragment k and k + K/2 are averaged in the first
    half's frame, ã_k ← ½(ã_k + P_a ã_{k+K/2}), and the second half is their
    mirror, ã_{k+K/2} = P_a ã_k. The sensed reference of a loop built on it is
    made symmetric the same way (:class:`ClosedLoop`). The states s̃ stay the
    tracked ones (the start state and the time and space scales use them).
    """
    K = ref.K
    if not ref.cyclic or K % 2:
        raise ValueError("a symmetric reference needs a cyclic one of an even number of fragments")
    h = K // 2
    if not np.array_equal(ref.stance[h:], 1 - ref.stance[:h]):
        raise ValueError(f"the half cycles' stance sides are not mirrored: {ref.stance.tolist()}")
    a = 0.5 * (ref.ctrl[:h] + skeleton.mirror_action(ref.ctrl[h:]))
    ctrl = np.concatenate([a, skeleton.mirror_action(a)])
    return dataclasses.replace(ref, ctrl=ctrl, symmetric=True)


def _symmetric_sensed(v: np.ndarray, sign: np.ndarray) -> np.ndarray:
    """Control points ``(2n + 1, d)`` of one cycle made mirror-symmetric over its halves."""
    n = (len(v) - 1) // 2
    out = np.array(v, float)
    first = 0.5 * (v[:n] + v[n : 2 * n] * sign)
    out[:n], out[n : 2 * n] = first, first * sign
    out[2 * n] = out[0]
    return out


def stance_schedule(contacts: np.ndarray, K: int, F: int) -> np.ndarray:
    """Stance side per fragment from per-step foot contacts ``(K*F + 1, nbody)``.

    The foot in contact for more of the fragment's steps; a flight fragment
    keeps the side of the stance before it (the take-off foot).
    """
    r = skeleton.BODY_NAMES.index("right_foot")
    lf = skeleton.BODY_NAMES.index("left_foot")
    out = np.full(K, -1)
    for k in range(K):
        seg = contacts[1 + k * F : 1 + (k + 1) * F]
        nr, nl = int(seg[:, r].sum()), int(seg[:, lf].sum())
        if nr or nl:
            out[k] = 0 if nr >= nl else 1
    known = np.flatnonzero(out >= 0)
    if len(known) == 0:
        return np.zeros(K, int)
    for k in range(K):
        if out[k] < 0:
            before = known[known < k]
            out[k] = out[before[-1]] if len(before) else out[known[-1]]  # wrap for a cycle
    return out


def run_reference(folder, *, cycle_start: int, cycle_fragments: int, F: int, dt: float):
    """The run's reference: one cycle of a tracking artifact, repeated."""
    arrays = artifact.load_tracking(folder)
    i0, kc = cycle_start, cycle_fragments
    ctrl = arrays["ctrl"][i0 * F : (i0 + kc) * F].reshape(kc, F, -1)
    s0 = i0 * F
    qpos = arrays["sim_qpos"][s0 : s0 + kc * F + 1]
    qvel = arrays["sim_qvel"][s0 : s0 + kc * F + 1]
    t = arrays["frame_states"][i0, 0] + dt * np.arange(len(qpos))
    states = np.concatenate([t[:, None], qpos, qvel], axis=1)
    if not np.array_equal(states[0], arrays["frame_states"][i0]) or not np.array_equal(
        states[-1, 1:], arrays["frame_states"][i0 + kc, 1:]
    ):
        raise ValueError(f"{folder}: per-step reference states disagree with the fragment states")
    contacts = arrays["sim_contacts"][i0 * F : (i0 + kc) * F + 1]
    stance = stance_schedule(contacts, kc, F)
    return FeedbackReference(ctrl, states, stance, np.zeros(kc, int), True, dt)


@dataclass
class Episode:
    """What closed-loop rollouts did.

    Attributes:
      fall_step: ``(b,)`` physics step of the fall, or -1.
      n_steps: steps simulated when nothing falls.
      boundary: ``(b, G + 1, 3)`` root position at each fragment boundary (NaN after a fall).
      heading: ``(b, G + 1)`` root heading (rad).
      head: ``(b, G + 1, 3)`` head relative to the CoM, facing frame (Eq. 8's d_h).
      touchdowns: ``(b, G)`` foot touch-downs per fragment.
      action_size: ``(b,)`` mean |δa| (rad) over the acted fragments.
      deviation: ``(b,)`` mean norm of the scaled deviation δs/σ_s over the
        control points before the fall: how far from the reference it ran.
      states: ``(b, n_points + 1, nstate)`` states at the control points (NaN
        after a fall), when asked for.
      boundary_deviation: ``(b, G + 1, n_max)`` the scaled deviation δs/σ_s
        (right-stance frame) at each fragment boundary, NaN after a fall.
      steps: per-step records when asked for: ``root`` (b, S, 3), ``contacts``
        (b, S, nbody; one step behind, as MuJoCo's sensors), ``sites`` and
        ``sensordata``; NaN (or False) after a fall.
      end_state: ``(b, nstate)`` the last state (at the fall, for a fallen one).
      obstacle_touch: ``(b,)`` whether a body not allowed on the obstacle
        touched it (the vault's box: anything but the hands), before any fall.
      qpos_first: ``(b, record_qpos_steps, nq)`` qpos of the first steps when asked
        for (NaN where a run had fallen before them).
    """

    fall_step: np.ndarray
    n_steps: int
    boundary: np.ndarray
    heading: np.ndarray
    head: np.ndarray
    touchdowns: np.ndarray
    action_size: np.ndarray
    deviation: np.ndarray
    states: np.ndarray | None = None
    boundary_deviation: np.ndarray | None = None
    steps: dict | None = None
    end_state: np.ndarray | None = None
    obstacle_touch: np.ndarray | None = None
    qpos_first: np.ndarray | None = None

    @property
    def survived(self) -> np.ndarray:
        return self.fall_step < 0

    def survival_steps(self) -> np.ndarray:
        return np.where(self.fall_step < 0, self.n_steps, self.fall_step)


@dataclass(frozen=True)
class Push:
    """A horizontal force on the pelvis: ``force`` (N, world x/y) from ``start`` for ``steps``."""

    start: np.ndarray  # (b,) physics step
    force: np.ndarray  # (b, 2)
    steps: int = 50


#: Steps (0.1 s) a foot must be off the ground before a new contact counts as a touch-down
#: (a foot that rolls heel-toe, or scuffs, does not step twice).
TOUCH_GAP = 50


class ClosedLoop:
    """Simulates a :class:`FeedbackReference` under feedback, batched."""

    def __init__(
        self,
        model: mujoco.MjModel,
        ref: FeedbackReference,
        structure: FeedbackStructure,
        *,
        fall_height: float = 0.5,
        allowed: tuple[str, ...] = skeleton.FOOT_BODIES,
        nthread: int | None = None,
        control_steps: int | None = None,
        phases=None,
        on_obstacle: tuple[str, ...] | None = None,
    ):
        """``on_obstacle``: the bodies that may touch a vault box (:attr:`Episode.obstacle_touch`
        flags any other); None: the box is not watched."""
        control_steps = ref.F if control_steps is None else int(control_steps)
        self.model = model
        self.ref = ref
        self.structure = structure
        self.fall_height = fall_height
        from terrain_runner.feedback.phases import ClockPhases

        self.phases = phases if phases is not None else ClockPhases(ref.phase)
        self.rollout = BatchRollout(model, nthread=nthread)
        self.sense = StateSensor(model)
        cs = contact_sensor_slice(model)
        self._contact_cols = np.arange(cs.start, cs.stop)
        self._bad = np.array([b not in allowed for b in skeleton.BODY_NAMES])
        self._feet = np.array([skeleton.BODY_NAMES.index(b) for b in skeleton.FOOT_BODIES])
        self._pelvis = model.body(skeleton.ROOT_BODY).id
        self._obstacle_cols = np.array(
            []
            if on_obstacle is None
            else [
                model.sensor_adr[k]
                for k in range(model.nsensor)
                if model.sensor(k).name.startswith("touch_")
                and model.sensor(k).name.split("_", 2)[2] not in on_obstacle
            ],
            int,
        )
        if ref.F % control_steps:
            raise ValueError(
                f"control_steps {control_steps} must divide the fragment's {ref.F} steps"
            )
        self.control_steps = control_steps
        # reference sensory vectors at every control point (and the one after the last)
        K, F, c = ref.K, ref.F, control_steps
        idx = np.arange(0, K * F + 1, c)
        frag = np.minimum(idx // F, K - 1)
        st = ref.stance[frag]
        if ref.cyclic:
            st[-1] = ref.stance[0]
        # the sensing frame: the reference's mean direction of travel, not the
        # pelvis yaw, which swings about ±10° in every running step
        _, q, _ = split_state(model, ref.states)
        yaw = quat.yaw(q[:, 3:7])
        self.frame_heading = float(np.angle(np.exp(1j * yaw).mean()))
        #: How fast the desired direction of travel turns (rad per fragment):
        #: a turning run (§4.1) senses in a frame that turns at this rate.
        self.heading_rate = 0.0
        #: The ground level (m) under the skill where its own world had z = 0: the
        #: policy senses heights from it and the fall height counts from it, so
        #: a skill runs the same on a course's raised ground (§5, composition).
        self.level = 0.0
        s_ref = self.sense(ref.states[idx], st, self.frame_heading)
        self._s_ref = [sensor_vector(s_ref, parts, st) for parts in structure.sensors]
        if ref.cyclic:
            # a tracked cycle never quite closes on itself (0.2-0.4 m/s of CoM
            # velocity for our run): spread the end-start mismatch linearly over
            # the cycle, so that the policy is steered to a periodic s̃
            w = (idx / idx[-1])[:, None]
            self._s_ref = [v - w * (v[-1] - v[0]) for v in self._s_ref]
        if ref.symmetric:
            if (len(idx) - 1) % 2:
                raise ValueError("a symmetric reference needs an even number of control points")
            self._s_ref = [
                _symmetric_sensed(v, mirror_sign(parts))
                for v, parts in zip(self._s_ref, structure.sensors, strict=True)
            ]
        self.steps_simulated = 0

    def frame_at(self, g: float) -> float:
        """The sensing frame's heading (rad) at fragment ``g`` of a run (a turn, if any)."""
        return self.frame_heading + self.heading_rate * g

    def simulate(
        self,
        start_states: np.ndarray,
        n_fragments: int,
        *,
        M: list[np.ndarray] | None = None,
        a_hat: np.ndarray | None = None,
        push: Push | None = None,
        frame_heading: np.ndarray | float | None = None,
        start_fragment: int = 0,
        first_action: np.ndarray | None = None,
        record_states: bool = False,
        record_steps: bool = False,
        ref_ctrl: np.ndarray | None = None,
        ref_sensory: list[np.ndarray] | None = None,
        record_qpos_steps: int = 0,
    ) -> Episode:
        """Run ``b`` rollouts for ``n_fragments`` control fragments.

        Args:
          start_states: ``(b, nstate)``.
          M: per phase, ``(b or 1, m, n_k)`` matrices; None is open loop.
          a_hat: ``(b or 1, n_phases, m)`` affine terms.
          push: optional pushes, one per rollout.
          frame_heading: the desired direction of travel (rad, scalar or
            ``(b,)``) at fragment 0, which the policy senses in; default the
            reference's. It turns by :attr:`heading_rate` every fragment
            (counted from fragment 0, so ``start_fragment`` carries on a turn).
          start_fragment: the reference fragment the start states are at.
          first_action: ``(b, m)`` actions (right-stance frame, like the
            policy's output) held over the first fragment instead of the
            policy's (the samples of guided learning), or ``(b, G', m)``
            actions for each of the first G' fragments (a schedule).
          record_states: keep the state at every control point (``Episode.states``).
          record_steps: keep per-step records for task checks (``Episode.steps``).
          ref_ctrl: ``(b, K, F, nu)`` each rollout's own open-loop targets ã
            instead of the reference's (a scaled reference, §4.1.1).
          ref_sensory: per phase, ``(b, n_points + 1, n_k)`` each rollout's own
            s̃ at the control points instead of the reference's.
          record_qpos_steps: keep the qpos of this many first physics steps
            (``Episode.qpos_first``): a foresight candidate's first fragment, for a video.
        """
        m, ref, s = self.model, self.ref, self.structure
        F = ref.F
        b = len(start_states)
        state = np.array(start_states, float)
        alive = np.ones(b, bool)
        fall = np.full(b, -1)
        G = n_fragments
        boundary = np.full((b, G + 1, 3), np.nan)
        heading = np.full((b, G + 1), np.nan)
        head = np.full((b, G + 1, 3), np.nan)
        touch = np.zeros((b, G), int)
        act_sum = np.zeros(b)
        act_n = np.zeros(b)
        dev_sum = np.zeros(b)
        dev_n = np.zeros(b)
        n_max = max(s.n(p) for p in range(s.n_phases))
        bdev = np.full((b, G + 1, n_max), np.nan)
        box_touch = np.zeros(b, bool)
        off_steps = np.full((b, 2), TOUCH_GAP)  # a contact at the very start counts as a step
        if a_hat is None:
            a_hat = np.zeros((1, s.n_phases, s.m))
        a_hat = np.broadcast_to(a_hat, (b, s.n_phases, s.m))
        if frame_heading is None:
            frame_heading = self.frame_heading
        frame = np.broadcast_to(np.asarray(frame_heading, float), (b,))
        c = self.control_steps
        per_frag = ref.F // c
        self.phases.start(b)
        if first_action is not None:
            first_action = np.asarray(first_action, float)
            if first_action.ndim == 2:
                first_action = first_action[:, None, :]
        n_ref = len(self._s_ref[0]) - 1  # control points per pass of the reference
        j0 = start_fragment * per_frag
        states_rec = (
            np.full((b, G * per_frag + 1, state.shape[1]), np.nan) if record_states else None
        )
        qpos_first = (
            np.full((b, record_qpos_steps, m.nq), np.nan) if record_qpos_steps > 0 else None
        )
        steps_rec = None
        if record_steps:
            S = G * ref.F
            steps_rec = {
                "root": np.full((b, S, 3), np.nan),
                "qpos": np.full((b, S, m.nq), np.nan),
                "contacts": np.zeros((b, S, len(self._bad)), bool),
                "sites": np.full((b, S, len(self.rollout._site_ids), 3), np.nan),
                "sensordata": np.full((b, S, m.nsensordata), np.nan),
            }
        for j in range(G * per_frag + 1):
            ids = np.flatnonzero(alive)
            if len(ids) == 0:
                break
            if record_states:
                states_rec[ids, j] = state[ids]
            g, o = divmod(j, per_frag)  # fragment, control point within it
            gr = start_fragment + g
            k = gr % ref.K if ref.cyclic else min(gr, ref.K - 1)
            jr = (j0 + j) % n_ref if ref.cyclic else min(j0 + j, n_ref)
            stance = np.full(len(ids), ref.stance[k])
            turned = self.heading_rate * (start_fragment + j / per_frag)
            sens = self.sense(state[ids], stance, frame[ids] + turned, self.level)
            if o == 0:
                _, qpos, _ = split_state(m, state[ids])
                boundary[ids, g] = qpos[:, 0:3]
                heading[ids, g] = sens.heading
                head[ids, g] = sens.head
            phv = self.phases.phase(ids, k)
            if ref_ctrl is None:
                u = np.broadcast_to(ref.ctrl[k, o * c : (o + 1) * c], (len(ids), c, m.nu)).copy()
            else:
                u = np.array(ref_ctrl[ids, k, o * c : (o + 1) * c])
            for ph in np.unique(phv):
                rows = np.flatnonzero(phv == ph)
                rid = ids[rows]
                parts = s.sensors[ph]
                st_rows = stance[rows]
                s_ref = self._s_ref[ph][jr] if ref_sensory is None else ref_sensory[ph][rid, jr]
                ds = sensor_vector(_take(sens, rows), parts, st_rows) - s_ref
                xs = ds / scale_vector(parts)
                dev_sum[rid] += np.linalg.norm(xs, axis=1)
                dev_n[rid] += 1
                if o == 0:
                    xm = xs
                    if s.mirror:
                        xm = np.where((st_rows == 1)[:, None], xs * mirror_sign(parts), xs)
                    bdev[rid, g, : xm.shape[1]] = xm
                if j == G * per_frag:
                    continue
                if first_action is not None and g < first_action.shape[1]:
                    da = delta_ctrl_batch(
                        s,
                        np.zeros((1, s.m, s.n(ph))),
                        first_action[rid, g],
                        ds,
                        ph,
                        st_rows == 1,
                        m.nu,
                    )
                    u[rows] += da[:, None, :]
                elif M is not None:
                    Mk = M[ph] if len(M[ph]) == 1 else M[ph][rid]
                    da = delta_ctrl_batch(s, Mk, a_hat[rid, ph], ds, ph, st_rows == 1, m.nu)
                    u[rows] += da[:, None, :]
                    act_sum[rid] += np.abs(da[:, s.action_index]).mean(axis=1)
                    act_n[rid] += 1
            if j == G * per_frag:
                break
            xfrc = None
            t0 = j * c
            if push is not None:
                steps = t0 + np.arange(c)
                on = (steps[None] >= push.start[ids, None]) & (
                    steps[None] < push.start[ids, None] + push.steps
                )
                if on.any():
                    xfrc = np.zeros((len(ids), c, m.nbody, 6))
                    xfrc[:, :, self._pelvis, 0:2] = on[..., None] * push.force[ids, None, :]
            eq_active, eq_data = self.phases.constraints(ids)
            res = self.rollout.rollout(
                state[ids], u, xfrc=xfrc, eq_active=eq_active, eq_data=eq_data
            )
            self.phases.observe(ids, res)
            self.steps_simulated += len(ids) * c
            con = res.sensordata[:, :, self._contact_cols] > 0  # (n, c, nbody), one step behind
            if qpos_first is not None and t0 < record_qpos_steps:
                k = min(c, record_qpos_steps - t0)
                qpos_first[ids, t0 : t0 + k] = res.qpos[:, :k]
            if steps_rec is not None:
                sl = slice(t0, t0 + c)
                steps_rec["root"][ids, sl] = res.qpos[:, :, 0:3]
                steps_rec["qpos"][ids, sl] = res.qpos
                steps_rec["contacts"][ids, sl] = con
                steps_rec["sites"][ids, sl] = res.sites
                steps_rec["sensordata"][ids, sl] = res.sensordata
            low = res.qpos[:, :, 2] < self.fall_height + self.level
            bad = con[:, :, self._bad].any(axis=2) | low
            bad[res.failed] = True
            fell = bad.any(axis=1)
            first = np.where(fell, bad.argmax(axis=1), -1)
            if len(self._obstacle_cols):
                on_box = (res.sensordata[:, :, self._obstacle_cols] > 0).any(axis=2)
                before = np.arange(c)[None] <= np.where(fell, first, c)[:, None]
                box_touch[ids] |= (on_box & before).any(axis=1)
            fall[ids[fell]] = t0 + first[fell]
            alive[ids[fell]] = False
            # touch-downs: a foot's contact begins after at least TOUCH_GAP steps off
            feet = con[:, :, self._feet]
            off = off_steps[ids]
            n_td = np.zeros(len(ids), int)
            for i in range(c):
                f = feet[:, i]
                n_td += (f & (off >= TOUCH_GAP)).sum(axis=1)
                off = np.where(f, 0, off + 1)
            off_steps[ids] = off
            touch[ids, g] += n_td
            state[ids] = res.end_state
        return Episode(
            fall_step=fall,
            n_steps=G * F,
            boundary=boundary,
            heading=heading,
            head=head,
            touchdowns=touch,
            action_size=np.where(act_n > 0, act_sum / np.maximum(act_n, 1), 0.0),
            deviation=dev_sum / np.maximum(dev_n, 1),
            states=states_rec,
            boundary_deviation=bdev,
            steps=steps_rec,
            end_state=state,
            obstacle_touch=box_touch,
            qpos_first=qpos_first,
        )


def _take(sens, rows: np.ndarray):
    """The rows of a :class:`~terrain_runner.sim.features.Sensors` batch."""
    import dataclasses

    return dataclasses.replace(
        sens, **{f.name: getattr(sens, f.name)[rows] for f in dataclasses.fields(sens)}
    )


def perturb_states(
    model: mujoco.MjModel,
    state: np.ndarray,
    n: int,
    rng: np.random.Generator,
    *,
    joint_sigma: float = 0.05,
    root_vel_sigma: float = 0.2,
    keep_lowest_point: bool = True,
) -> np.ndarray:
    """``n`` copies of ``state`` with start-state noise (the issue's σ: 0.05 rad, 0.2 m/s).

    See :func:`~terrain_runner.sim.simulation.perturb_rows`.
    """
    from terrain_runner.sim.simulation import perturb_rows

    return perturb_rows(
        model,
        np.repeat(np.asarray(state, float)[None], n, axis=0),
        rng,
        joint_sigma=joint_sigma,
        root_vel_sigma=root_vel_sigma,
        keep_lowest_point=keep_lowest_point,
    )
