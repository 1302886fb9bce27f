"""Cycles survived by the run, open loop against balance (a figure).

Reads the per-trial files that `CYCLES_JSON=F python scripts/feedback/trunk_run.py ...`
writes, and draws one histogram row per noise level.

Usage: python scripts/feedback/plot_run_cycles.py OUT.png LABEL=FILE.json [LABEL=FILE.json ...]
"""

import json
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

out = Path(sys.argv[1])
by_noise = defaultdict(list)
for arg in sys.argv[2:]:
    label, path = arg.split("=", 1)
    doc = json.loads(Path(path).read_text())
    by_noise[doc["noise"]].append((label, np.asarray(doc["cycles"])))
rows = sorted(by_noise, reverse=True)
fig, axes = plt.subplots(len(rows), 1, figsize=(7, 2.2 * len(rows)), sharex=True, squeeze=False)
bins = np.linspace(0, 12, 49)
for ax, noise in zip(axes[:, 0], rows, strict=True):
    for label, c in by_noise[noise]:
        ax.hist(c, bins=bins, alpha=0.6, label=f"{label}: median {np.median(c):.2f}")
    ax.set_title(f"start noise {noise:g} of the harness's ({len(c)} trials)", fontsize=9)
    ax.set_ylabel("trials")
    ax.legend(fontsize=8)
axes[-1, 0].set_xlabel("run cycles survived (of 20; 0.8 s each)")
fig.tight_layout()
fig.savefig(out, dpi=110)
print(f"wrote {out}")
