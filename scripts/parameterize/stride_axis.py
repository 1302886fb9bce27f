"""The straight run family's strides: each ϕ = 0 sample of a speed-axis walk, and l(v) fitted to them.

    python scripts/parameterize/stride_axis.py FOLDER

FOLDER is a run skill folder with a speed-axis walk
(``terrain-runner parameterize FOLDER --axis speed``, checkpoint
``parameterize_predictor_corrector_speed_axis.json``). Prints each sample's
θ, whether it was solved, its validation and its γ, α, β and step rate; then
the step-length model l(v) = a·v + b fitted to the solved samples' simulated
steps (4 fresh noisy starts each, as ``terrain-runner parameterize`` fits it
over a plane walk's straight centres). Writes nothing.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from terrain_runner.parameterize.continuation import Walk
from terrain_runner.parameterize.run_train import step_length_model
from terrain_runner.parameterize.train import load_family


def main() -> None:
    folder = Path(sys.argv[1])
    path = folder / "parameterize_predictor_corrector_speed_axis.json"
    if not path.is_file():
        sys.exit(
            f"{path}: no speed-axis walk; run `terrain-runner parameterize {folder} --axis speed`"
        )
    walk = Walk.from_dict(json.loads(path.read_text())["walk"])
    fam = load_family(folder, nthread=2)
    print("| v* (m/s) | solved | validation | γ | α | β | step rate (f*) |")
    print("|---|---|---|---|---|---|---|")
    for s in walk.samples:
        z = np.array(s.z)
        rate = fam.c_f / z[-1]
        print(
            f"| {s.theta[1]:g} | {'yes' if s.solved else 'no'} | {s.validation:.0%} | "
            f"{fam.gamma(z):.3f} | {z[-2]:.3f} | {z[-1]:.3f} | {rate:.2f} ({fam.f_star(s.theta[1]):.2f}) |"
        )
    solved = [s for s in walk.solved if abs(s.theta[0]) < 1e-9]
    if len({s.theta[1] for s in solved}) < 2:
        sys.exit("fewer than two solved speeds: no step-length fit")
    m = step_length_model(fam, solved)
    print(
        f"l(v) = {m['a']:.3f} v + {m['b']:.3f} m, R² {m['r2']:.3f}, over {m['n']} runs at "
        f"{m['speed_range_mps'][0]:.2f}-{m['speed_range_mps'][1]:.2f} m/s ({m['core_seconds']:.0f} core-s)"
    )


if __name__ == "__main__":
    main()
