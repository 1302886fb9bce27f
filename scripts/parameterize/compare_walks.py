"""Predictor-corrector against naive continuation, from their two walk checkpoints.

    python scripts/parameterize/compare_walks.py skills/jump

Prints, for the heights both walks solved, how many CMA-ES searches each ran
and the core-seconds each spent on them, and the totals of each whole walk
(which also hold its failed samples at the frontier).
"""

import json
import sys
from pathlib import Path

folder = Path(sys.argv[1] if len(sys.argv) > 1 else "skills/jump")
walks = {}
for method in ("predictor_corrector", "naive"):
    path = folder / f"parameterize_{method}.json"
    walks[method] = json.loads(path.read_text())["walk"]["samples"]


def solved(samples):
    return {round(s["theta"], 4): s for s in samples if s["solved"]}


pc, nv = solved(walks["predictor_corrector"]), solved(walks["naive"])
common = sorted(set(pc) & set(nv))
print(f"heights both solved: {common}")
rows = []
for name, d in (("predictor-corrector", pc), ("naive", nv)):
    opt = sum(d[h]["optimized"] for h in common)
    core = sum(d[h]["core_seconds"] for h in common)
    rows.append((name, opt, core))
    print(f"{name:20s} on those: {opt:2d} searches, {core:6.0f} core-s")
(_, o1, c1), (_, o2, c2) = rows
print(f"naive / predictor-corrector: {o2 / max(o1, 1):.2f}x searches, {c2 / c1:.2f}x core-s")
for name, samples in walks.items():
    s = samples
    print(
        f"whole walk {name:20s}: {len(s)} samples, {sum(x['solved'] for x in s)} solved, "
        f"{sum(x['optimized'] for x in s)} searches, {sum(x['core_seconds'] for x in s):.0f} core-s"
    )
