"""Contact-model variants for experiments on the run (a measurement, not the package's model).

`apply(name)` wraps `terrain_runner.tracking.track.scene_model` so that every
scene built afterwards (tracking, the feedback setup) has the variant's
contact settings. Variants:
  elliptic: elliptic friction cones with impratio 10 (less slip at the feet);
  firm:     elliptic, plus stiffer contact (solref 0.01) and friction 1.0.

Track with one:  python scripts/feedback/contact_variant.py VARIANT FOLDER [track options]
                 (FOLDER gets the run's recipe if it has none)
Use it later:    VARIANT=elliptic RUN_FOLDER=FOLDER python scripts/feedback/trunk_run.py ...
"""

import sys

import mujoco

from terrain_runner.tracking import track

_base = track.scene_model


def apply(name: str) -> None:
    def scene_model(course):
        m = _base(course)
        if name in ("elliptic", "firm"):
            m.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
            m.opt.impratio = 10.0
        if name == "firm":
            m.geom_solref[:, 0] = 0.01
            m.geom_friction[:, 0] = 1.0
        return m

    track.scene_model = scene_model


if __name__ == "__main__":
    import shutil
    from pathlib import Path

    from terrain_runner.cli import main

    folder = Path(sys.argv[2])
    if not (folder / "recipe.yaml").exists():  # the run's recipe, tracked in FOLDER
        folder.mkdir(parents=True, exist_ok=True)
        shutil.copy("skills/run/recipe.yaml", folder / "recipe.yaml")
    apply(sys.argv[1])
    rc = main(["track", str(folder), *sys.argv[3:]])
    if rc == 0:
        rc = main(["evaluate", sys.argv[2], "--stage", "track", "--record"])
    sys.exit(rc)
