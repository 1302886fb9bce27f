"""Member laws: the run law re-learned around each of the family's centres (§4.1; the
paper's M′ re-learned around a member, ALGORITHMS.md §1's guided labels).

Every member of the run family shares its stride base's law M_k, â_k (Eqs. 1-3),
learned around the straight run; z moves only â (a_r, a_l). Around a turning
member that law is a poor model: under the family's foresight (8 samples, σ 0.1)
the member at (4°, 4 m/s) keeps 5 % of the grid's runs up 10 cycles, while 32
samples at σ 0.2 keep 95 % (``scripts/parameterize/turn_ceiling.py``). That
stronger foresight is too slow to run (4× the compute), so here it is the
teacher:

1. from ``starts`` fresh noisy starts, the teacher runs ``fragments`` fragments
   of the member. At each it samples ``samples`` actions around the current
   law's (σ = ``sigma`` rad), scores each over the fragment plus ``lookahead``
   fragments with the law acting in the look-ahead, labels the fragment with the
   soft-min mean of its candidates (:func:`~terrain_runner.feedback.guided_law.
   soft_min_labels`) and executes the label;
2. one ridge fit per fragment k of the cycle fits the labels' residual from the
   member's own law: ΔM_k, Δâ_k, shrunk toward no change (``ridge``), so that a
   few hundred labels a fragment correct the law rather than replace it;
3. the next round labels around the corrected law (DAgger), and the fit uses all
   rounds' labels.

A straight member is its own mirror image: its fragments k and k + K/2 share one
fit on both half cycles' labels (already mirrored into the right-stance frame),
as the symmetric law does. A right turn's correction is its left turn's with the
half cycles swapped, ΔM_k(−ϕ) = ΔM_{k+K/2}(ϕ), as z's a_r and a_l swap
(:func:`~terrain_runner.parameterize.run_family.mirror_z`).

Between centres the corrections are interpolated over θ = (ϕ, v) like z, by Eq. 7
over the mirrored centres (:func:`~terrain_runner.parameterize.continuation.
plane_rbf`), so every member the runner, the grid and ``play`` build gets one.

The corrections live in ``member_laws.npz`` beside ``family.npz``, with the
centres' θ and z they were learned around: a family walked again no longer
matches, and loading it says so. Learning is one task per centre
(:mod:`terrain_runner.parallel`), each checkpointed as it finishes, so a rerun
resumes.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from terrain_runner.errors import InputError

#: the corrections, beside the family's ``family.npz``
MEMBER_LAWS_FILE = "member_laws.npz"
#: finished centres of a learning run that has not ended yet
CHECKPOINT = "member_laws_checkpoint.npz"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class MemberLawConfig:
    """Settings of member-law learning (a run recipe's ``parameterize.member_laws``).

    Attributes:
      rounds: DAgger rounds per centre.
      starts, fragments: noisy starts per round and fragments the teacher runs each.
      samples, sigma, lookahead: the teacher's foresight (candidates per fragment,
        their σ in rad, fragments simulated after a candidate's own).
      temperature: the soft-min's temperature, × the costs' standard deviation.
      ridge: the fit's shrinkage toward no correction.
      fall_cost: a candidate's cost for a fall within its horizon.
      seed: seeds the starts and the teacher's samples.
    """

    rounds: int = 2
    starts: int = 24
    fragments: int = 40
    samples: int = 32
    sigma: float = 0.2
    lookahead: int = 3
    temperature: float = 0.2
    ridge: float = 3.0
    fall_cost: float = 50.0
    seed: int = 0

    def __post_init__(self) -> None:
        if min(self.rounds, self.starts, self.fragments, self.samples) < 1:
            raise ValueError("rounds, starts, fragments and samples must be >= 1")
        if self.sigma <= 0 or self.temperature <= 0 or self.ridge < 0 or self.lookahead < 0:
            raise ValueError("need sigma > 0, temperature > 0, ridge >= 0 and lookahead >= 0")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict | None) -> MemberLawConfig:
        d = dict(d or {})
        unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
        if unknown:
            raise ValueError(f"member_laws: unknown keys {sorted(unknown)}")
        return cls(**d)


# ---- learning one centre ------------------------------------------------------------
def teacher_round(family, theta, z, policy, cfg: MemberLawConfig, r: int):
    """One round of the teacher around ``policy`` at member (θ, z).

    Returns ``(x, y, k, kept)``: every visited fragment's scaled, mirrored deviation
    δs/σ_s, its soft-min label, its fragment of the cycle, and the share of the
    teacher's runs still up at the end.
    """
    from terrain_runner.feedback.distill import deviations
    from terrain_runner.feedback.foresight import ForesightController
    from terrain_runner.feedback.guided_law import soft_min_labels

    base_ctl = family.controller(theta, z)
    loop = base_ctl.loop
    s, K = loop.structure, loop.ref.K
    fs = dataclasses.replace(
        family.foresight, samples=cfg.samples, sigma=cfg.sigma, lookahead=cfg.lookahead,
        fall_cost=cfg.fall_cost,
    )  # fmt: skip
    teacher = ForesightController(loop, policy, fs)
    M, A = [m[None] for m in policy.M], policy.a_hat[None]
    starts = family.noisy_starts(cfg.starts, np.random.default_rng([cfg.seed, 11, r]))
    state = family.start_states(z, starts)
    rng = np.random.default_rng([cfg.seed, 12, r])
    alive = np.ones(cfg.starts, bool)
    xs, ys, ks = [], [], []
    N = cfg.samples
    for g in range(cfg.fragments):
        noise = rng.standard_normal((cfg.starts, N, s.m))  # drawn for every row: reproducible
        ids = np.flatnonzero(alive)
        if len(ids) == 0:
            break
        x = deviations(loop, state[ids], g)
        base = teacher.law_action(state[ids], g)
        cand = np.clip(base[:, None] + cfg.sigma * noise[ids], -s.action_limit, s.action_limit)
        cand[:, 0] = base
        cost, _, _ = teacher._cost(
            np.repeat(state[ids], N, axis=0), g, cand.reshape(-1, s.m), cfg.lookahead
        )
        cost = cost.reshape(len(ids), N)
        y = soft_min_labels(cand, cost, cost >= cfg.fall_cost, cfg.temperature, "std")
        xs.append(x)
        ys.append(y)
        ks.append(np.full(len(ids), g % K))
        e1 = loop.simulate(state[ids], 1, M=M, a_hat=A, start_fragment=g, first_action=y)
        alive[ids[e1.fall_step >= 0]] = False
        state[ids] = e1.end_state
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(ks), float(alive.mean())


def fit_correction(policy, x, y, k, *, ridge: float, pooled: bool, action_limit: float):
    """ΔM ``(K, m, n)`` and Δâ ``(K, m)``: per fragment, the ridge fit of the labels'
    residual from ``policy``'s clipped action. ``pooled``: fragments k and k + K/2
    share one fit (a member that is its own mirror image)."""
    K = len(policy.M)
    m, n = policy.M[0].shape
    law = np.stack([policy.M[kk] @ xi + policy.a_hat[kk] for xi, kk in zip(x, k, strict=True)])
    resid = y - np.clip(law, -action_limit, action_limit)
    groups = np.asarray(k) % (K // 2) if pooled else np.asarray(k)
    dM, da = np.zeros((K, m, n)), np.zeros((K, m))
    for g in range(K // 2 if pooled else K):
        sel = groups == g
        if not sel.any():
            continue
        Xa = np.hstack([x[sel], np.ones((sel.sum(), 1))])
        R = ridge * np.eye(n + 1)
        R[-1, -1] = 1e-9  # the offset is (almost) not shrunk
        W = np.linalg.solve(Xa.T @ Xa + R, Xa.T @ resid[sel])
        for kk in (g, g + K // 2) if pooled else (g,):
            dM[kk], da[kk] = W[:-1].T, W[-1]
    return dM, da


def corrected(policy, dM: np.ndarray, da: np.ndarray):
    """``policy`` with ΔM and Δâ added."""
    M = tuple(Mk + d for Mk, d in zip(policy.M, dM, strict=True))
    return dataclasses.replace(policy, M=M, a_hat=np.asarray(policy.a_hat) + da)


def learn_centre(family, theta, z, cfg: MemberLawConfig, progress=None) -> dict:
    """DAgger around one centre: ``{"dM", "da", "rounds"}`` (see the module docstring)."""
    t0 = time.process_time()
    theta = tuple(float(t) for t in theta)
    z = np.asarray(z, float)
    law0 = family.controller(theta, z, correct=False).policy
    limit = family.setup.structure.action_limit
    pooled = abs(theta[0]) < 1e-9
    xs, ys, ks, rounds = [], [], [], []
    policy = law0
    dM = da = None
    for r in range(cfg.rounds):
        x, y, k, kept = teacher_round(family, theta, z, policy, cfg, r)
        xs.append(x)
        ys.append(y)
        ks.append(k)
        dM, da = fit_correction(
            law0, np.concatenate(xs), np.concatenate(ys), np.concatenate(ks),
            ridge=cfg.ridge, pooled=pooled, action_limit=limit,
        )  # fmt: skip
        policy = corrected(law0, dM, da)
        rounds.append({"round": r, "labels": int(sum(map(len, ks))), "teacher_kept": kept})
        if progress is not None:
            progress(
                f"θ=({theta[0]:g}°, {theta[1]:g} m/s) round {r}: {rounds[-1]['labels']} labels, "
                f"the teacher kept {kept:.0%}"
            )
    return {
        "theta": list(theta),
        "dM": dM.astype(np.float32),
        "da": da.astype(np.float32),
        "rounds": rounds,
        "core_seconds": time.process_time() - t0,
    }


# ---- the stored corrections -------------------------------------------------------
@dataclass
class MemberLaws:
    """Corrections at the family's left-turn centres (ϕ ≥ 0) and how to interpolate them.

    Attributes:
      theta: ``(C, 2)`` the centres' (ϕ°, v).
      z: ``(C, dim)`` the centres' z when they were learned (a changed family no
        longer matches).
      dM, da: ``(C, K, m, n)`` and ``(C, K, m)`` the corrections.
      scale: the RBF's axis scale (ϕ°, v) per lattice step.
    """

    theta: np.ndarray
    z: np.ndarray
    dM: np.ndarray
    da: np.ndarray
    scale: tuple[float, float]
    meta: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        self._predict = None

    def mirrored(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every centre and, for ϕ > 0, its right turn: half cycles swapped."""
        th, dM, da = [], [], []
        h = self.dM.shape[1] // 2
        for t, m, a in zip(self.theta, self.dM, self.da, strict=True):
            th.append(t)
            dM.append(m)
            da.append(a)
            if abs(t[0]) > 1e-9:
                th.append([-t[0], t[1]])
                dM.append(np.roll(m, h, axis=0))
                da.append(np.roll(a, h, axis=0))
        return np.array(th, float), np.array(dM), np.array(da)

    def at(self, theta) -> tuple[np.ndarray, np.ndarray]:
        """ΔM and Δâ at θ: Eq. 7 over the mirrored centres."""
        if self._predict is None:
            from terrain_runner.parameterize.model import plane_rbf

            th, dM, da = self.mirrored()
            flat = np.hstack([dM.reshape(len(th), -1), da.reshape(len(th), -1)])
            self._predict = plane_rbf(th, flat, self.scale)
        out = self._predict(np.array(theta, float))[0]
        C, K, m, n = self.dM.shape
        return out[: K * m * n].reshape(K, m, n), out[K * m * n :].reshape(K, m)

    def save(self, path: Path) -> None:
        tmp = str(path) + ".tmp.npz"
        np.savez_compressed(
            tmp, theta=self.theta, z=self.z, dM=self.dM.astype(np.float32),
            da=self.da.astype(np.float32), scale=np.array(self.scale, float),
            meta=np.array(json.dumps({"version": FORMAT_VERSION, **self.meta})),
        )  # fmt: skip
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: Path) -> MemberLaws:
        try:
            with np.load(path, allow_pickle=False) as f:
                meta = json.loads(str(f["meta"]))
                if meta.get("version") != FORMAT_VERSION:
                    raise InputError(
                        path, f"format {meta.get('version')}, expected {FORMAT_VERSION}"
                    )
                return cls(
                    np.array(f["theta"]), np.array(f["z"]), np.array(f["dM"], float),
                    np.array(f["da"], float), tuple(np.array(f["scale"]).tolist()), meta,
                )  # fmt: skip
        except (OSError, KeyError, ValueError) as e:
            raise InputError(path, f"not a member-laws file ({e})") from None

    def check(self, path: Path, thetas: np.ndarray, Z: np.ndarray, K: int, shape) -> None:
        """Raise unless these corrections were learned on the family with these centres."""
        left = thetas[:, 0] >= -1e-9
        ours = {tuple(np.round(t, 6)): z for t, z in zip(self.theta, self.z, strict=True)}
        theirs = {tuple(np.round(t, 6)): z for t, z in zip(thetas[left], Z[left], strict=True)}
        same = set(ours) <= set(theirs) and all(
            np.allclose(ours[t], theirs[t], atol=1e-9) for t in ours
        )
        if not same or self.dM.shape[1:] != (K, *shape):
            raise InputError(
                path,
                "learned on another family (its centres or law differ from family.npz's): "
                "rerun `terrain-runner parameterize SKILL --member-laws`",
            )


# ---- the command ------------------------------------------------------------------
def learn_member_laws(folder: Path, family, cfg: MemberLawConfig, *, engine=None, quiet=False):
    """Learn a correction at every left-turn centre of ``folder``'s family; write
    :data:`MEMBER_LAWS_FILE`. Each centre is a task (:mod:`terrain_runner.parallel`);
    finished centres are checkpointed and a rerun with the same settings skips them."""
    from terrain_runner.parallel import SERIAL, map_tasks
    from terrain_runner.parameterize.model import family_model

    folder = Path(folder).resolve()
    thetas, Z, _ = family_model(folder, family.dim)
    left = thetas[:, 0] >= -1e-9
    centres = [
        (list(map(float, t)), list(map(float, z)))
        for t, z in zip(thetas[left], Z[left], strict=True)
    ]
    ckpt_path = folder / CHECKPOINT
    settings = {"config": cfg.to_dict(), "centres": centres}
    done: dict[int, dict] = {}
    if ckpt_path.is_file():
        with np.load(ckpt_path, allow_pickle=False) as f:
            if json.loads(str(f["settings"])) == settings:
                for i in np.array(f["index"]).tolist():
                    done[i] = {
                        "dM": np.array(f[f"dM{i}"]), "da": np.array(f[f"da{i}"]),
                        **json.loads(str(f[f"rec{i}"])),
                    }  # fmt: skip

    def save_ckpt():
        tmp = str(ckpt_path) + ".tmp.npz"
        arrays = {}
        for i, d in done.items():
            arrays[f"dM{i}"], arrays[f"da{i}"] = d["dM"], d["da"]
            arrays[f"rec{i}"] = np.array(
                json.dumps({k: d[k] for k in ("theta", "rounds", "core_seconds")})
            )
        np.savez_compressed(
            tmp,
            settings=np.array(json.dumps(settings)),
            index=np.array(sorted(done), int),
            **arrays,
        )
        os.replace(tmp, ckpt_path)

    todo = [i for i in range(len(centres)) if i not in done]
    tasks = [
        {"folder": str(folder), "theta": centres[i][0], "z": centres[i][1], "cfg": cfg.to_dict()}
        for i in todo
    ]

    def on_result(j, out):
        done[todo[j]] = out
        save_ckpt()

    t_wall = time.perf_counter()
    res = map_tasks(
        "terrain_runner.workers:member_law_centre", tasks, engine=engine or SERIAL,
        desc="member laws", progress=not quiet, on_result=on_result,
        label=lambda i, t: f"{i} (ϕ = {t['theta'][0]:g}°, v = {t['theta'][1]:g} m/s)",
    )  # fmt: skip
    order = range(len(centres))
    core = float(sum(done[i]["core_seconds"] for i in order))
    laws = MemberLaws(
        theta=np.array([centres[i][0] for i in order]),
        z=np.array([centres[i][1] for i in order]),
        dM=np.stack([done[i]["dM"] for i in order]),
        da=np.stack([done[i]["da"] for i in order]),
        scale=(family.cfg.grid[1], family.cfg.grid[0]),
        meta={"config": cfg.to_dict(), "core_seconds": core},
    )
    laws.save(folder / MEMBER_LAWS_FILE)
    ckpt_path.unlink(missing_ok=True)
    return {
        "config": cfg.to_dict(),
        "centres": [
            {
                "phi_deg": done[i]["theta"][0],
                "v_mps": done[i]["theta"][1],
                "rounds": done[i]["rounds"],
            }
            for i in order
        ],
        "core_seconds": core,
        "wall_seconds_this_call": time.perf_counter() - t_wall,
        "parallel": res.engine,
    }
