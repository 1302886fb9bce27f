"""One skill, loaded once from its folder: what every command and every worker uses.

A skill folder (``skills/<name>``) holds a recipe, a ``skill.json`` and ``.npz``
arrays, each stage's in its own file. :class:`Skill` reads them in one place, each
piece once, when first asked for:

- :attr:`Skill.recipe`, :attr:`Skill.doc` (``skill.json``);
- :attr:`Skill.track`, :attr:`Skill.model`, :attr:`Skill.reference` (s̃, ã: §3's
  tracking), :attr:`Skill.setup` (the feedback sets);
- :attr:`Skill.law` (δa = M·δs + â, §3) and :attr:`Skill.foresight` (its sampled
  foresight, ALGORITHMS.md §1); :meth:`Skill.loop` and :meth:`Skill.controller` build
  the closed loop and the controller on a given number of threads;
- :meth:`Skill.family` (§4's continuation family, on a given scene);
- :meth:`Skill.transition` (§5's learned transIn or transOut, or None).

A worker of :mod:`terrain_runner.parallel` is passed a folder and a seed and calls
:func:`load_skill`, which keeps one :class:`Skill` per folder in the process (read
again when a file in the folder changes): a worker that runs many tasks of one
skill reads it once. Nothing here is pickled. The loader assembles a skill from
every stage, so the stages themselves do not import it: their workers' tasks live in
:mod:`terrain_runner.workers`.
"""

from __future__ import annotations

import functools
from pathlib import Path


class Skill:
    """A skill folder's pieces, each read once, when first asked for (module docstring)."""

    def __init__(self, folder: str | Path):
        from terrain_runner.errors import InputError
        from terrain_runner.tracking import artifact

        self.folder = Path(folder).resolve()
        if not (self.folder / artifact.SKILL_FILE).is_file():
            raise InputError(self.folder, f"no skill folder here (expected {artifact.SKILL_FILE})")
        self._families: dict = {}

    @property
    def name(self) -> str:
        return self.recipe.skill

    @functools.cached_property
    def recipe(self):
        from terrain_runner.tracking.recipe import load_recipe

        return load_recipe(self.folder / "recipe.yaml")

    @functools.cached_property
    def doc(self) -> dict:
        from terrain_runner.tracking import artifact

        return artifact.read_skill_json(self.folder)

    @functools.cached_property
    def _setup(self):
        from terrain_runner.feedback.setup import load_setup

        return load_setup(self.folder)

    @property
    def track(self) -> dict:
        return self._setup[1]

    @property
    def model(self):
        return self._setup[2]

    @property
    def reference(self):
        """The tracked reference (s̃, ã) the feedback acts around."""
        return self._setup[3]

    @property
    def setup(self):
        return self._setup[4]

    @functools.cached_property
    def law(self):
        """The learned linear feedback law (``feedback.npz``)."""
        from terrain_runner.feedback.policy import FeedbackPolicy
        from terrain_runner.feedback.setup import require_policy

        return FeedbackPolicy.load(require_policy(self.folder), self.setup.structure)

    @property
    def foresight(self):
        """The recipe's foresight (``feedback.foresight``), or None: the law alone."""
        return self.setup.foresight_config()

    def loop(self, nthread: int | None = 1):
        """A fresh closed loop on the skill's own course, on ``nthread`` threads."""
        from terrain_runner.feedback.setup import make_loop

        return make_loop(self.name, self.model, self.reference, self.setup, nthread=nthread)

    def controller(self, nthread: int | None = 1, loop=None):
        """The skill's controller: its law under its foresight (or alone, with none)."""
        from terrain_runner.feedback.foresight import ForesightConfig, ForesightController

        fcfg = self.foresight or ForesightConfig(enabled=False)
        return ForesightController(loop or self.loop(nthread), self.law, fcfg)

    def family(self, nthread: int | None = 1, scene=None):
        """The continuation family (§4), built from this skill's pieces. On the skill's own
        course (``scene`` None) one per thread count is kept; on another scene (a course
        the runner crosses) a new one is built, since it simulates that scene."""
        from terrain_runner.parameterize.train import load_family

        if scene is not None:
            return load_family(self.folder, nthread=nthread, scene=scene)
        if nthread not in self._families:
            self._families[nthread] = load_family(self.folder, nthread=nthread)
        return self._families[nthread]

    def transition(self, phase: str = "in") -> dict | None:
        """The learned transIn (``"in"``) or transOut (``"out"``), or None."""
        from terrain_runner.compose.artifact import load_transition

        return load_transition(self.folder, phase)


#: The skills loaded in this process: folder -> (its files' signature, the Skill).
_LOADED: dict[str, tuple[tuple, Skill]] = {}


def _signature(folder: Path) -> tuple:
    """Each file's name, size and modification time: a skill learned again (a new
    ``feedback.npz``, ``family.npz``, ...) is a new signature, and is read again."""
    out = []
    for f in sorted(folder.iterdir()):
        if f.is_file():
            st = f.stat()
            out.append((f.name, st.st_size, st.st_mtime_ns))
    return tuple(out)


def load_skill(folder: str | Path) -> Skill:
    """The :class:`Skill` of ``folder``, one per folder in this process, read again when
    any of its files has changed since."""
    path = Path(folder).resolve()
    sig = _signature(path) if path.is_dir() else ()
    got = _LOADED.get(str(path))
    if got is None or got[0] != sig:
        got = (sig, Skill(path))
        _LOADED[str(path)] = got
    return got[1]
