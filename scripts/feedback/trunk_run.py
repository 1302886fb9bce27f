"""The run's open loop plus SIMBICON-style balance (a measurement).

Around the tracked run reference ã, every CONTROL steps:
- the stance hip's target is turned so that the pelvis moves to its reference
  world orientation (the "virtual trunk" of SIMBICON, with position servos:
  the stance thigh is held by the ground, so rotating the hip target by the
  pelvis error rotates the pelvis);
- the swing hip's target is taken relative to the reference pelvis instead of
  the actual one, plus foot placement about the world axes,
  θ = c_d·δd + c_v·δv (Yin et al. 2007), δ against the reference.

Prints 20-cycle survival from the harness's noisy starts.

Usage: python scripts/feedback/trunk_run.py TRIALS NOISE (GAINS… | RESULT.json)

Environment switches (all off by default): EXACTV=1 CoM velocity from
MuJoCo instead of differences; FACING=1 deviations in the heading-error
frame; SEAM=1 the cycle's end-start mismatch spread over the cycle; SYNC=1
clock reset at touch-downs; CONTROL=steps between actions (5);
RUN_FOLDER=another tracked run; CYCLES_JSON=file for the per-trial cycles; LEGACY=1 the first measurements' loop (see LEGACY below).
"""

import sys
import time
from pathlib import Path

import os

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation as R

from terrain_runner.character import skeleton
from terrain_runner.feedback.evaluate import _noisy_starts
from terrain_runner.feedback.train import load_setup
from terrain_runner.sim.simulation import STATE_SPEC

if os.environ.get("VARIANT"):  # a contact-model variant (contact_variant.py)
    sys.path.insert(0, str(Path(__file__).parent))
    import contact_variant

    contact_variant.apply(os.environ["VARIANT"])
RUN_FOLDER = Path(os.environ.get("RUN_FOLDER", "skills/run"))
skill, track, model, ref, setup = load_setup(RUN_FOLDER)
K, F = ref.K, ref.F
T = K * F
u_ref = ref.ctrl.reshape(T, -1)
nq = model.nq
J = {j.name: j for j in skeleton.JOINTS}
bid = {n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in skeleton.BODY_NAMES}
foot_ids = [bid["right_foot"], bid["left_foot"]]
HIP = ["right_hip", "left_hip"]


def q_xyzw(q_wxyz):
    return np.array([q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]])


# reference pelvis orientation, CoM, CoM velocity and stance-foot position at every step
d = mujoco.MjData(model)
ref_pel, ref_com, ref_comv, ref_foot = [], [], [], []
for t in range(T + 1):
    mujoco.mj_setState(model, d, ref.states[t], STATE_SPEC)
    mujoco.mj_forward(model, d)
    ref_pel.append(R.from_quat(q_xyzw(d.qpos[3:7])))
    ref_com.append(d.subtree_com[bid["pelvis"]].copy())
    ref_foot.append(d.xpos[foot_ids].copy())
ref_com = np.array(ref_com)
ref_foot = np.array(ref_foot)
dt = model.opt.timestep
ref_comv = np.gradient(ref_com, dt, axis=0)
EXACT_V = os.environ.get("EXACTV", "0") == "1" or os.environ.get("LEGACY", "0") != "1"
if EXACT_V:
    _v = []
    for t in range(T + 1):
        mujoco.mj_setState(model, d, ref.states[t], STATE_SPEC)
        mujoco.mj_forward(model, d)
        mujoco.mj_subtreeVel(model, d)
        _v.append(d.subtree_linvel[0].copy())
    ref_comv = np.array(_v)
stance_of_step = np.repeat(ref.stance, F)  # 0 right, 1 left
from terrain_runner.tracking import artifact  # noqa: E402

_arr = artifact.load_tracking(RUN_FOLDER)
_i0 = int(track["metrics"]["cycle_start_fragment"])
_con = _arr["sim_contacts"][_i0 * F : _i0 * F + T + 1][1:]  # contact at the end of step t
TD = []  # reference touch-down step per foot: first contact after >= 50 steps off
for fi in [skeleton.BODY_NAMES.index(b) for b in ("right_foot", "left_foot")]:
    c = np.concatenate([_con[:, fi].astype(bool)] * 2)
    TD.append(sorted({t % T for t in range(T, 2 * T) if c[t] and not c[t - 50 : t].any()}))
SYNC_WINDOW = 60

if os.environ.get("SEAM", "0") == "1":  # spread the cycle's end-start mismatch over the cycle
    w = np.arange(T + 1) / T
    e_pel = (ref_pel[T].inv() * ref_pel[0]).as_rotvec()
    ref_pel = [ref_pel[t] * R.from_rotvec(w[t] * e_pel) for t in range(T + 1)]
    rel = ref_com[:, None, :] - ref_foot
    e_rel = rel[0] - rel[T]
    e_rel[:, 0] = 0.0  # forward: the cycle advances
    rel = rel + w[:, None, None] * e_rel
    ref_foot = ref_com[:, None, :] - rel
    e_v = ref_comv[0] - ref_comv[T]
    ref_comv = ref_comv + w[:, None] * e_v


FACING = os.environ.get("FACING", "0") == "1"
#: LEGACY=1: as the first measurements (docs/feedback.md, fifth session):
#: the whole target (ã too) held between actions, CoM and foot positions
#: compared with the reference one step ahead of them (MuJoCo computes them
#: before the step's integration), CoM velocity by differences. The default
#: holds only the feedback, compares at the matching step, and reads the CoM
#: velocity from MuJoCo.
LEGACY = os.environ.get("LEGACY", "0") == "1"


def _yaw(q):
    x = q.apply([1.0, 0.0, 0.0])
    return float(np.arctan2(x[1], x[0]))


ref_yaw = np.array([_yaw(q) for q in ref_pel])
GAIN_NAMES = (
    "k_roll", "k_pitch", "k_yaw", "k_sw", "cd_x", "cv_x", "cd_y", "cv_y", "k_chest", "lean_v",
    "knee_z", "knee_vz", "ankle_vx", "ankle_vy", "ankle_z", "ankle_vz",
)
KNEE = ["right_knee", "left_knee"]
ANKLE = ["right_ankle", "left_ankle"]


def simulate(
    start, g, cycles=20, control=int(os.environ.get("CONTROL", "5")), sync=os.environ.get("SYNC", "0") == "1"
):
    k_st = np.array(g[0:3])
    k_sw, cdx, cvx, cdy, cvy, k_ch, lean = g[3:10]
    kz, kvz, kax, kay, kaz, kavz = (list(g[10:16]) + [0.0] * 6)[:6]
    mujoco.mj_setState(model, d, start, STATE_SPEC)
    d.qacc_warmstart[:] = 0
    mujoco.mj_forward(model, d)
    prev_com = d.subtree_com[0].copy()
    ch = J["chest"].ctrl_adr
    tau = 0
    off_steps = [100, 100]
    dev_sum, dev_n = 0.0, 0
    simulate.dev = 10.0
    simulate.boundary = []
    for step in range(cycles * T):
        t = tau % T
        if sync and step % control == 0:
            for f in range(2):
                on = any(
                    foot_ids[f] in (model.geom_bodyid[c.geom[0]], model.geom_bodyid[c.geom[1]])
                    for c in d.contact[: d.ncon]
                )
                if on and off_steps[f] >= 50:
                    for td in TD[f]:
                        e = (td - t + T // 2) % T - T // 2
                        if abs(e) <= SYNC_WINDOW:
                            tau += e
                            t = tau % T
                off_steps[f] = 0 if on else off_steps[f] + control
        tau += 1
        if step % control == 0:
            u = u_ref[t].copy()
            st = stance_of_step[t]
            sw = 1 - st
            com = d.subtree_com[0].copy()
            tl = t if LEGACY or not step else (t - 1) % T  # the step com and xpos belong to
            if EXACT_V:
                mujoco.mj_subtreeVel(model, d)
                comv = d.subtree_linvel[0].copy()
            else:
                comv = (com - prev_com) / (control * dt) if step else ref_comv[t]
            prev_com = com
            dd = (com - d.xpos[foot_ids[st]]) - (ref_com[tl] - ref_foot[tl, st])
            dv = comv - ref_comv[tl]
            q_p = R.from_quat(q_xyzw(d.qpos[3:7]))
            if FACING:  # deviations in the frame turned by the heading error
                psi = _yaw(q_p) - ref_yaw[t]
                Rz = R.from_rotvec([0.0, 0.0, psi])
                dd = Rz.inv().apply(dd)
                dv = comv - Rz.apply(ref_comv[tl])
                dv = Rz.inv().apply(dv)
            q_des = R.from_rotvec([0.0, lean * dv[0], 0.0]) * ref_pel[t]
            r = (q_p.inv() * q_des).as_rotvec()  # pelvis frame, current -> desired
            dev_now = r @ r + 0.25 * dv @ dv + 4.0 * (com[2] - ref_com[tl, 2]) ** 2
            dev_sum += dev_now
            dev_n += 1
            if t == 0 and step:
                simulate.boundary.append(dev_now)
            ja = J[HIP[st]].ctrl_adr
            u[ja : ja + 3] = (R.from_rotvec(-k_st * r) * R.from_rotvec(u[ja : ja + 3])).as_rotvec()
            phi = np.array([cdy * dd[1] + cvy * dv[1], -(cdx * dd[0] + cvx * dv[0]), 0.0])
            ja = J[HIP[sw]].ctrl_adr
            if FACING:
                phi = Rz.apply(phi)
            world = R.from_rotvec(phi) * q_p * R.from_rotvec(k_sw * r)
            u[ja : ja + 3] = (q_p.inv() * world * R.from_rotvec(u[ja : ja + 3])).as_rotvec()
            u[ch : ch + 3] = (R.from_rotvec(k_ch * r) * R.from_rotvec(u[ch : ch + 3])).as_rotvec()
            jk = J[KNEE[st]].ctrl_adr
            dz = com[2] - ref_com[tl, 2]
            u[jk] += kz * dz + kvz * dv[2]
            jn = J[ANKLE[st]].ctrl_adr
            u[jn] += kay * dv[1]
            u[jn + 1] += kax * dv[0] + kaz * dz + kavz * dv[2]
            delta = u - u_ref[t]
        # the feedback is held between actions; the open-loop ã changes every step
        d.ctrl[:] = u if LEGACY else u_ref[t] + delta
        mujoco.mj_step(model, d)
        if step % 10 == 0:
            simulate.dev = dev_sum / max(dev_n, 1)
            if d.qpos[2] < 0.5:
                return tau / T
            for c in d.contact[: d.ncon]:
                for b in (model.geom_bodyid[c.geom[0]], model.geom_bodyid[c.geom[1]]):
                    if b != 0 and b not in foot_ids:
                        return tau / T
    return tau / T


if __name__ == "__main__":
    n = int(sys.argv[1])
    noise = float(sys.argv[2])
    if sys.argv[3].endswith(".json"):  # a trunk_cma.py result, at full precision
        import json

        gains = list(json.loads(Path(sys.argv[3]).read_text())["best"])
    else:
        gains = [float(x) for x in sys.argv[3:]]
    gains += [0.0] * (len(GAIN_NAMES) - len(gains))
    rng = np.random.default_rng(0)
    starts = _noisy_starts(model, ref, n, rng, noise) if noise > 0 else ref.start_state[None]
    t0 = time.time()
    cyc = np.array([simulate(s, gains) for s in starts])
    if os.environ.get("CYCLES_JSON"):  # per-trial cycles, for plot_run_cycles.py
        import json

        Path(os.environ["CYCLES_JSON"]).write_text(
            json.dumps({"noise": noise, "gains": gains, "cycles": cyc.tolist()})
        )
    print(
        f"gains {gains} noise {noise}: median {np.median(cyc):.2f} cycles, "
        f"20-cycle {np.mean(cyc >= 20) * 100:.0f} %, {time.time() - t0:.1f} s",
        np.round(cyc, 2) if len(cyc) <= 20 else f"quartiles {np.round(np.percentile(cyc, [25, 75]), 2)}",
    )
