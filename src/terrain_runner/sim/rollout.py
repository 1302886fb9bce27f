"""Batched rollouts: N start states × N PD-target sequences on all cores.

This is the workhorse of sampling (SAMCON, §3) and of policy search (CMA-ES):
simulate many short open-loop fragments from saved states and read back end
states plus per-step features. It wraps ``mujoco.batch.Batch``, whose results
are bit-identical to a plain loop of ``mj_step`` over one ``MjData`` per
simulation at any thread count (tested in ``tests/test_rollout.py``).

A simulation that blows up (NaN, exploding velocities, or a MuJoCo warning
such as a bad acceleration) is reported in :attr:`RolloutResult.failed`, with
the step it failed at; the others are unaffected. Nothing raises and nothing
hangs.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np

from terrain_runner.sim.features import SENSOR_SITES, site_ids
from terrain_runner.sim.simulation import STATE_SPEC, is_blown_up, split_state, state_size

_CTRL = mujoco.mjtState.mjSTATE_CTRL.value
_XFRC = mujoco.mjtState.mjSTATE_XFRC_APPLIED.value
_EQ = mujoco.mjtState.mjSTATE_EQ_ACTIVE.value


@dataclass(frozen=True)
class RolloutResult:
    """What a batched rollout returns.

    Per-step records are taken after each physics step. ``qpos``/``qvel`` are
    the state after the step; ``sensordata`` and ``sites`` are, as in MuJoCo,
    computed before that step's integration (one step behind the state).

    Attributes:
      end_state: ``(nbatch, nstate)`` full-physics state after the last step.
      qpos: ``(nbatch, nstep, nq)``.
      qvel: ``(nbatch, nstep, nv)``.
      sensordata: ``(nbatch, nstep, nsensordata)``: CoM, CoM velocity, and one
        contact count per body (see the humanoid's sensors).
      sites: ``(nbatch, nstep, nsite, 3)`` positions of
        :data:`~terrain_runner.sim.features.SENSOR_SITES`.
      failed: ``(nbatch,)`` True where the simulation blew up.
      fail_step: ``(nbatch,)`` first failed step, or -1.
    """

    end_state: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    sensordata: np.ndarray
    sites: np.ndarray
    failed: np.ndarray
    fail_step: np.ndarray


def default_threads() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class BatchRollout:
    """Simulate many fragments at once on ``nthread`` threads.

    The underlying ``mujoco.batch.Batch`` is kept between calls of the same
    batch size, so repeated calls cost only the simulation.
    """

    def __init__(self, model: mujoco.MjModel, *, nthread: int | None = None):
        self.model = model
        self.nthread = default_threads() if nthread is None else int(nthread)
        if self.nthread < 1:
            raise ValueError(f"nthread must be >= 1, got {nthread}")
        self._batches: dict[int, mujoco.batch.Batch] = {}
        self._site_ids = site_ids(model, SENSOR_SITES)
        self.nstate = state_size(model)
        if self.nstate != 1 + model.nq + model.nv:
            # activations, history or plugin state would need their own rows
            raise ValueError("BatchRollout supports models whose state is time, qpos and qvel")

    #: Batch sizes kept ready: a controller that alternates between a few sizes
    #: (candidates, then the run) does not rebuild its batch at every call.
    KEEP_BATCHES = 4

    def _get_batch(self, n: int) -> mujoco.batch.Batch:
        batch = self._batches.pop(n, None)
        if batch is None:
            batch = mujoco.batch.Batch(self.model, nsim=n, nthread=self.nthread)
        self._batches[n] = batch  # most recently used last
        while len(self._batches) > self.KEEP_BATCHES:
            self._batches.pop(next(iter(self._batches)))
        return batch

    def rollout(
        self,
        initial_state: np.ndarray,
        ctrl: np.ndarray,
        *,
        xfrc: np.ndarray | None = None,
        eq_active: np.ndarray | None = None,
        eq_data: np.ndarray | None = None,
    ) -> RolloutResult:
        """Roll out PD-target sequences from full-physics states.

        Args:
          initial_state: ``(nbatch or 1, nstate)`` full-physics states
            (:func:`~terrain_runner.sim.simulation.get_state`).
          ctrl: ``(nbatch or 1, nstep, nu)`` PD targets, one row per physics step.
          xfrc: optional ``(nbatch or 1, nstep, nbody, 6)`` external wrenches
            (force, torque; world frame, at each body's CoM) per step: the pushes
            of a robustness test. Never used to help a controller.
          eq_active: optional ``(nbatch or 1, neq)`` which equality constraints
            are on during the call (default: all off), and ``eq_data`` their
            ``(nbatch or 1, neq, 12)`` parameters (default: the model's): the
            vault's hand-box joint, switched per trial.

        Returns:
          A :class:`RolloutResult`. The solver warm-start is zeroed at the
          start, so the result depends only on the inputs.
        """
        m = self.model
        s0 = np.atleast_2d(np.asarray(initial_state, float))
        u = np.asarray(ctrl, float)
        if u.ndim == 2:
            u = u[None]
        if s0.shape[-1] != self.nstate:
            raise ValueError(f"initial_state must have {self.nstate} columns, got {s0.shape}")
        if u.ndim != 3 or u.shape[-1] != m.nu:
            raise ValueError(f"ctrl must be (nbatch, nstep, {m.nu}), got {u.shape}")
        n = max(len(s0), len(u))
        nstep = u.shape[1]
        s0 = np.broadcast_to(s0, (n, self.nstate))
        u = np.ascontiguousarray(np.broadcast_to(u, (n, nstep, m.nu)))

        # Load each start state into its row: time, qpos, qvel; zero the rest
        # (warm-start, applied forces, controls) so that runs are reproducible.
        batch = self._get_batch(n)
        batch.state[:] = 0.0
        t, qpos, qvel = split_state(m, s0)
        batch.bind("time")[:] = t
        batch.bind("qpos")[:] = qpos
        batch.bind("qvel")[:] = qvel

        out = {
            "qpos": np.empty((n, nstep, m.nq)),
            "qvel": np.empty((n, nstep, m.nv)),
            "sensordata": np.empty((n, nstep, m.nsensordata)),
            "site_xpos": np.empty((n, nstep, m.nsite, 3)),
        }
        mj_failed = np.zeros(n, bool)
        spec = _CTRL
        parts = [u]
        if xfrc is not None:
            f = np.asarray(xfrc, float)
            if f.ndim == 3:
                f = f[None]
            if f.shape[-2:] != (m.nbody, 6) or f.shape[1] != nstep:
                raise ValueError(f"xfrc must be (nbatch, {nstep}, {m.nbody}, 6), got {f.shape}")
            f = np.broadcast_to(f, (n, nstep, m.nbody, 6)).reshape(n, nstep, m.nbody * 6)
            parts.append(f)
            spec |= _XFRC
        if eq_active is not None and m.neq:
            e = np.broadcast_to(np.asarray(eq_active, float).reshape(-1, m.neq), (n, m.neq))
            parts.append(np.broadcast_to(e[:, None, :], (n, nstep, m.neq)))
            spec |= _EQ
        if len(parts) > 1:
            u = np.ascontiguousarray(np.concatenate(parts, axis=-1))
        if m.neq:
            data = batch.expand("eq_data")
            data[:] = m.eq_data if eq_data is None else np.broadcast_to(eq_data, data.shape)
        try:
            batch.rollout(nstep, control=u, control_spec=spec, record=tuple(out), out=out)
        except mujoco.batch.SimulationError as e:
            mj_failed[e.ids] = True

        # A simulation whose warnings rose stopped stepping (its records repeat);
        # one whose state is NaN or exploding has blown up.
        warned = batch.warning[:, :, 1].sum(axis=1) > 0
        bad = is_blown_up(out["qpos"], out["qvel"])  # (n, nstep)
        failed = bad.any(axis=1) | warned | mj_failed
        fail_step = np.where(bad.any(axis=1), bad.argmax(axis=1), -1)
        if (failed & (fail_step < 0)).any():
            fail_step = np.where(failed & (fail_step < 0), _first_repeat(out["qpos"]), fail_step)

        end = np.empty((n, self.nstate))
        end[:, 0] = batch.bind("time")
        end[:, 1 : 1 + m.nq] = out["qpos"][:, -1]
        end[:, 1 + m.nq :] = out["qvel"][:, -1]
        return RolloutResult(
            end_state=end,
            qpos=out["qpos"],
            qvel=out["qvel"],
            sensordata=out["sensordata"],
            sites=out["site_xpos"][:, :, self._site_ids],
            failed=failed,
            fail_step=fail_step,
        )


def _first_repeat(qpos: np.ndarray) -> np.ndarray:
    """Per simulation, the first step after which the records stop changing."""
    if qpos.shape[1] < 2:  # one step: nothing to compare
        return np.zeros(len(qpos), int)
    same = (qpos[:, 1:] == qpos[:, :-1]).all(axis=-1)
    # index of the first step of the trailing run of identical records
    trailing = np.flip(np.cumprod(np.flip(same, axis=1), axis=1), axis=1).astype(bool)
    first = np.where(trailing.any(axis=1), trailing.argmax(axis=1) + 1, qpos.shape[1] - 1)
    return first


def rollout_loop(
    model: mujoco.MjModel,
    initial_state: np.ndarray,
    ctrl: np.ndarray,
    *,
    xfrc: np.ndarray | None = None,
    eq_active: np.ndarray | None = None,
    eq_data: np.ndarray | None = None,
) -> RolloutResult:
    """The same rollout as :class:`BatchRollout`, as a plain Python ``mj_step`` loop.

    The reference the batched path is tested against, bit for bit.
    """
    from terrain_runner.sim.simulation import set_state

    s0 = np.atleast_2d(np.asarray(initial_state, float))
    u = np.asarray(ctrl, float)
    if u.ndim == 2:
        u = u[None]
    n = max(len(s0), len(u))
    nstep = u.shape[1]
    s0 = np.broadcast_to(s0, (n, s0.shape[-1]))
    u = np.broadcast_to(u, (n, nstep, model.nu))
    ids = site_ids(model, SENSOR_SITES)
    qpos = np.empty((n, nstep, model.nq))
    qvel = np.empty((n, nstep, model.nv))
    sens = np.empty((n, nstep, model.nsensordata))
    sites = np.empty((n, nstep, len(ids), 3))
    end = np.empty((n, s0.shape[-1]))
    failed = np.zeros(n, bool)
    fail_step = np.full(n, -1)
    d = mujoco.MjData(model)
    saved_eq = np.array(model.eq_data)
    for i in range(n):
        mujoco.mj_resetData(model, d)
        set_state(model, d, s0[i])
        if model.neq:
            d.eq_active[:] = 0
            if eq_active is not None:
                d.eq_active[:] = np.broadcast_to(
                    np.asarray(eq_active).reshape(-1, model.neq), (n, model.neq)
                )[i]
            model.eq_data[:] = (
                saved_eq if eq_data is None else np.broadcast_to(eq_data, (n,) + saved_eq.shape)[i]
            )
        for k in range(nstep):
            d.ctrl[:] = u[i, k]
            if xfrc is not None:
                d.xfrc_applied[:] = np.broadcast_to(xfrc, (n, nstep, model.nbody, 6))[i, k]
            mujoco.mj_step(model, d)
            qpos[i, k], qvel[i, k] = d.qpos, d.qvel
            sens[i, k] = d.sensordata
            sites[i, k] = d.site_xpos[ids]
            if not failed[i] and is_blown_up(d.qpos, d.qvel):
                failed[i], fail_step[i] = True, k
        mujoco.mj_getState(model, d, end[i], STATE_SPEC)
    if model.neq:
        model.eq_data[:] = saved_eq
    return RolloutResult(end, qpos, qvel, sens, sites, failed, fail_step)
