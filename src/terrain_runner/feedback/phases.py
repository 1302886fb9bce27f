"""Phase detection for the multi-phase clearing skills (§3), from the simulated state.

A multi-phase policy δa = M_k δs + â_k switches k on events of the rollout
itself, not on the clock alone, so a trial that is early or late still uses
the matrix of the phase it is in:

- vault: phase 1 (reach and lift-off) ends when the CoM passes the point where
  a hand first touched the box; phase 2 (over the box) ends when a foot first
  touches anything but the box; phase 3 runs on;
- drop-roll: phase 1 ends when both feet are off the ledge for a whole control
  interval; phase 2 (the drop) ends when both feet have landed on the lower
  ground; phase 3 (the roll) ends when the CoM passes the knee of the first
  lower leg that touches the ground; phase 4 (standing up) runs on.

A detector sees each control interval's per-step records
(:class:`~terrain_runner.sim.rollout.RolloutResult`) after it is simulated;
phases only advance.
"""

from __future__ import annotations

import mujoco
import numpy as np

from terrain_runner.character import skeleton
from terrain_runner.sim.features import SENSOR_SITES, contact_sensor_slice
from terrain_runner.skills import SKILL_RULES


class ClockPhases:
    """The reference's phase of each fragment (one phase for a one-phase policy)."""

    def __init__(self, ref_phase: np.ndarray):
        self.ref_phase = np.asarray(ref_phase, int)
        self.n = int(self.ref_phase.max()) + 1

    def start(self, b: int) -> None:
        pass

    def phase(self, ids: np.ndarray, k: int) -> np.ndarray:
        return np.full(len(ids), self.ref_phase[k])

    def observe(self, ids: np.ndarray, res) -> None:
        pass

    def constraints(self, ids: np.ndarray):
        """Equality constraints to switch on per rollout: ``(eq_active, eq_data)`` or Nones."""
        return None, None


class _EventPhases(ClockPhases):
    n = 1

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.n = type(self).n
        cs = contact_sensor_slice(model)
        self._contact = {b: cs.start + i for i, b in enumerate(skeleton.BODY_NAMES)}
        self._com = model.sensor("com").adr[0]
        self._touch = {}
        for k in range(model.nsensor):
            name = model.sensor(k).name
            if name.startswith("touch_"):
                body = name.split("_", 2)[2]
                self._touch.setdefault(body, []).append(model.sensor_adr[k])
        self._site = {n: i for i, n in enumerate(SENSOR_SITES)}

    def start(self, b: int) -> None:
        self.ph = np.zeros(b, int)

    def phase(self, ids: np.ndarray, k: int) -> np.ndarray:
        return self.ph[ids]

    def _touching(self, res, body: str) -> np.ndarray:
        """``(n, steps)`` whether ``body`` touches a vault box."""
        cols = self._touch.get(body, [])
        if not cols:
            return np.zeros(res.sensordata.shape[:2], bool)
        return (res.sensordata[:, :, cols] > 0).any(-1)

    def _contact_of(self, res, body: str) -> np.ndarray:
        return res.sensordata[:, :, self._contact[body]] > 0


class VaultPhases(_EventPhases):
    """Vault: reach (hand to box), over the box, landing and run-out.

    With ``grip`` the hand–box contact is a ball-and-socket joint (§4.2): the
    scene's ``grip_<hand>`` connect constraint holds the hand where it first
    touched the box, from the next control point until the CoM passes it.
    """

    n = 3

    def __init__(self, model: mujoco.MjModel, *, grip: bool = True):
        super().__init__(model)
        names = [model.equality(i).name for i in range(model.neq)]
        self._grip = (
            {h: names.index(f"grip_{h}") for h in skeleton.HAND_BODIES if f"grip_{h}" in names}
            if grip
            else {}
        )

    def start(self, b: int) -> None:
        super().start(b)
        self.anchor_x = np.full(b, np.nan)
        self.anchor = np.full((b, 3), np.nan)
        self.hand = np.full(b, -1)

    def observe(self, ids: np.ndarray, res) -> None:
        com_x = res.sensordata[:, -1, self._com]
        for h, (hand, site) in enumerate(
            (("right_hand", "right_wrist"), ("left_hand", "left_wrist"))
        ):
            t = self._touching(res, hand)
            new = np.isnan(self.anchor_x[ids]) & t.any(1) & (self.ph[ids] == 0)
            if new.any():
                first = t.argmax(1)
                p = res.sites[np.arange(len(ids)), first, self._site[site]]
                self.anchor_x[ids[new]] = p[new, 0]
                self.anchor[ids[new]] = p[new]
                self.hand[ids[new]] = h
        ph = self.ph[ids]
        passed = (ph == 0) & ~np.isnan(self.anchor_x[ids]) & (com_x > self.anchor_x[ids])
        ph = np.where(passed, 1, ph)
        landed = np.zeros(len(ids), bool)
        for foot in skeleton.FOOT_BODIES:
            landed |= (self._contact_of(res, foot) & ~self._touching(res, foot)).any(1)
        ph = np.where((ph == 1) & landed, 2, ph)
        self.ph[ids] = ph

    def constraints(self, ids: np.ndarray):
        if not self._grip:
            return None, None
        m = self.model
        active = np.zeros((len(ids), m.neq), bool)
        data = np.broadcast_to(m.eq_data, (len(ids),) + m.eq_data.shape).copy()
        hold = (self.ph[ids] == 0) & (self.hand[ids] >= 0)
        for h, hand in enumerate(skeleton.HAND_BODIES):
            if hand not in self._grip:
                continue
            e = self._grip[hand]
            rows = hold & (self.hand[ids] == h)
            active[rows, e] = True
            # the wrist site is the hand body's origin: hold that point where it touched
            data[rows, e, 0:3] = 0.0
            data[rows, e, 3:6] = self.anchor[ids[rows]]
        if not active.any():
            return None, None
        return active, data


class DropRollPhases(_EventPhases):
    """Drop-roll: lift-off, drop, roll, stand up."""

    n = 4

    def start(self, b: int) -> None:
        super().start(b)
        self.landed = np.zeros((b, 2), bool)
        self.knee_x = np.full(b, np.nan)

    def observe(self, ids: np.ndarray, res) -> None:
        feet = np.stack([self._contact_of(res, f) for f in skeleton.FOOT_BODIES], -1)  # (n, s, 2)
        ph = self.ph[ids]
        airborne = ~feet.any(-1).any(1)
        ph = np.where((ph == 0) & airborne, 1, ph)
        in2 = ph == 1
        land = self.landed[ids] | (in2[:, None] & feet.any(1))
        self.landed[ids] = land
        ph = np.where(in2 & land.all(1), 2, ph)
        com_x = res.sensordata[:, -1, self._com]
        for shin in ("right_shin", "left_shin"):
            t = self._contact_of(res, shin)
            new = (ph == 2) & np.isnan(self.knee_x[ids]) & t.any(1)
            if new.any():
                first = t.argmax(1)
                # where the kneeling lower leg lies: its ankle at the first touch
                site = "right_ankle" if shin.startswith("right") else "left_ankle"
                x = res.sites[np.arange(len(ids)), first, self._site[site], 0]
                self.knee_x[ids[new]] = x[new]
        ph = np.where((ph == 2) & ~np.isnan(self.knee_x[ids]) & (com_x > self.knee_x[ids]), 3, ph)
        self.ph[ids] = ph


def detector_for(skill: str, model: mujoco.MjModel, ref_phase: np.ndarray, *, grip: bool = False):
    kind = SKILL_RULES[skill].phases if skill in SKILL_RULES else "clock"
    if kind == "vault":
        return VaultPhases(model, grip=grip)
    if kind == "drop-roll":
        return DropRollPhases(model)
    return ClockPhases(ref_phase)
