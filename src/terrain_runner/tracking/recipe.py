"""Skill recipes: which clip, which edits, which course, which SAMCON settings.

A recipe is the readable, versioned input of ``terrain-runner track``:
``skills/<skill>/recipe.yaml``. Anyone with the source clips rebuilds the
skill's reference from it. Example::

    skill: run
    clip: deepmimic/humanoid3d_run.txt     # relative to the mocap folder, or a shipped name
    edits:                                 # applied in order, see EDITS
      - symmetric_cycle: {}
      - smooth_lateral_com: {}
      - shift_phase: {frames: 8}
      - looped: {cycles: 3}
    course: flat
    cyclic: true
    samcon: {n_samples: 1000, n_saved: 100, n_passes: 2, seed: 0}
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field

import yaml

from terrain_runner.errors import InputError, require_file
from terrain_runner.motion.clip import MotionClip
from terrain_runner.motion.load import mocap_dir
from terrain_runner.skills import SKILL_RULES
from terrain_runner.tracking.samcon import SamconConfig

SKILLS = tuple(SKILL_RULES)


def _edits() -> dict[str, Callable[..., MotionClip]]:
    from terrain_runner.motion import authoring

    return {
        "symmetric_cycle": lambda c, **kw: c.symmetric_cycle(**kw),
        "shift_phase": lambda c, frames: c.shift_phase(frames),
        "looped": lambda c, cycles: c.looped(cycles),
        "cut": lambda c, start, stop: c.cut(start, stop),
        "mirror": lambda c: c.mirror(),
        "resample": lambda c, fps: c.resample(fps),
        "time_scaled": lambda c, beta: c.time_scaled(beta),
        "space_scaled": lambda c, alpha: c.space_scaled(alpha),
        "as_loop": lambda c: c.replace(loop=True),
        "smooth_lateral_com": lambda c, **kw: authoring.smooth_lateral_com(c, **kw),
        "smooth_vertical_com": lambda c, **kw: authoring.smooth_vertical_com(c, **kw),
        "ballistic_flight": lambda c, **kw: authoring.ballistic_flight(c, **kw),
        "stride_scaled": lambda c, **kw: authoring.stride_scaled(c, **kw),
        "cleanup": lambda c: _cleanup(c),
        "face_course": lambda c, **kw: authoring.face_course(c, **kw),
        "pin_to_course": lambda c, **kw: authoring.pin_to_course(c, **kw),
        "clear_floor": lambda c, **kw: authoring.clear_floor(c, **kw),
        "drop_splice": lambda c, **kw: authoring.drop_splice(c, **kw),
    }


def _cleanup(c: MotionClip) -> MotionClip:
    from terrain_runner.motion.retarget import cleanup_clip

    return cleanup_clip(c)


@dataclass(frozen=True)
class Recipe:
    """A parsed ``recipe.yaml``."""

    skill: str
    clip: str
    edits: tuple[tuple[str, dict], ...] = ()
    course: str = "flat"
    cyclic: bool = False
    samcon: dict = field(default_factory=dict)
    feedback: dict = field(default_factory=dict)
    parameterize: dict = field(default_factory=dict)
    compose: dict = field(default_factory=dict)
    #: where the reference starts: None, the clip's first frame; else the run's state
    #: at the switch (:class:`~terrain_runner.compose.handover.HandoverStart`)
    start: dict | None = None
    path: str = ""

    def samcon_config(self, **overrides) -> SamconConfig:
        return SamconConfig.from_dict({**self.samcon, **overrides})

    def to_dict(self) -> dict:
        return {
            "skill": self.skill,
            "clip": self.clip,
            "edits": [{name: dict(args)} for name, args in self.edits],
            "course": self.course,
            "cyclic": self.cyclic,
            "samcon": dict(self.samcon),
            "feedback": dict(self.feedback),
            "parameterize": dict(self.parameterize),
            "compose": dict(self.compose),
            **({"start": dict(self.start)} if self.start is not None else {}),
        }


def load_recipe(path: str | os.PathLike) -> Recipe:
    p = require_file(path)
    try:
        with open(p) as f:
            doc = yaml.safe_load(f)
    except yaml.YAMLError as e:
        line = getattr(getattr(e, "problem_mark", None), "line", None)
        raise InputError(
            p, f"not valid YAML ({e})", line=None if line is None else line + 1
        ) from None
    if not isinstance(doc, dict):
        raise InputError(p, "expected a mapping with skill, clip, edits, course, samcon")
    unknown = set(doc) - {
        "skill",
        "clip",
        "edits",
        "course",
        "cyclic",
        "samcon",
        "feedback",
        "parameterize",
        "compose",
        "start",
    }
    if unknown:
        raise InputError(p, f"unknown recipe keys {sorted(unknown)}")
    for key in ("skill", "clip"):
        if not isinstance(doc.get(key), str):
            raise InputError(p, f"'{key}' must be a string")
    known = _edits()
    edits = []
    for i, item in enumerate(doc.get("edits") or []):
        if not (isinstance(item, dict) and len(item) == 1):
            raise InputError(
                p, f"edit {i} must be a one-key mapping such as {{looped: {{cycles: 3}}}}"
            )
        ((name, args),) = item.items()
        if name not in known:
            raise InputError(p, f"edit {i}: unknown edit {name!r}; known: {sorted(known)}")
        edits.append((name, dict(args or {})))
    samcon = doc.get("samcon") or {}
    try:
        SamconConfig.from_dict(samcon)
    except (TypeError, ValueError) as e:
        raise InputError(p, f"samcon: {e}") from None
    start = doc.get("start")
    if start is not None and not isinstance(start, dict):
        raise InputError(p, "'start' must be a mapping such as {source: run, speed: 3.0}")
    return Recipe(
        skill=doc["skill"],
        clip=doc["clip"],
        edits=tuple(edits),
        course=str(doc.get("course", "flat")),
        cyclic=bool(doc.get("cyclic", False)),
        samcon=samcon,
        feedback=dict(doc.get("feedback") or {}),
        parameterize=dict(doc.get("parameterize") or {}),
        compose=dict(doc.get("compose") or {}),
        start=None if start is None else dict(start),
        path=p,
    )


def build_clip(recipe: Recipe, *, clip_path: str | None = None) -> MotionClip:
    """Load the recipe's clip and apply its edits in order."""
    from terrain_runner.motion.load import load_clip, shipped_clip_path

    spec = clip_path or recipe.clip
    if clip_path is None and shipped_clip_path(spec) is None and not os.path.isabs(spec):
        base = mocap_dir()
        if base is None or not (base / spec.split(":")[0]).exists():
            raise InputError(
                spec,
                "clip not found: put the mocap clips in ../shared/mocap (see README, 'Motion clips'), "
                "set TERRAIN_RUNNER_MOCAP, or pass --clip FILE",
            )
        spec = str(base / spec)
    clip = load_clip(spec)
    known = _edits()
    for name, args in recipe.edits:
        clip = known[name](clip, **args)
    return clip.replace(name=recipe.skill)
