"""``terrain-runner retarget-report``: foot contact quality of every clip.

For each clip (default: every clip under ``shared/mocap``), load it with
:func:`~terrain_runner.motion.load.load_clip_result` and print one line:

* duration (s) and mean horizontal root speed (m/s) of the result;
* foot contact frames (right + left, detected on the source);
* foot height error in those frames, ``|lowest sole point - surface|`` (cm,
  mean and max), of the source and of the result;
* foot skating in those frames: the mean horizontal speed of the lowest sole
  point (cm/s), of the source and of the result.

A clip passes when the result's maximum height error is within 3 cm and its
skating is at most the source's. The maximum is used, not a percentile: a
single sinking frame is what a physics-based tracker trips over.

"Source" is the input before our processing: for a BVH / keypoint file the
keypoints (toe/heel on the sole), for a DeepMimic clip its direct conversion
(:func:`~terrain_runner.motion.deepmimic.load_deepmimic`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from terrain_runner.errors import InputError
from terrain_runner.motion import load as loader

#: Pass criteria.
MAX_HEIGHT_ERROR_M = 0.03

_CLIP_SUFFIXES = (".txt", ".bvh", ".npz")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "files",
        nargs="*",
        metavar="FILE",
        help="clips to check (file.npz:name for one LAAS clip); default: every clip in shared/mocap",
    )
    parser.add_argument("--json", metavar="OUT", help="also write the numbers to this JSON file")
    parser.add_argument(
        "--mocap-dir",
        metavar="DIR",
        help="folder of the clips (default: shared/mocap found upwards)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar (e.g. in CI logs)")
    # the old spelling, kept working but not advertised
    parser.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)


# ---------------------------------------------------------------------------
# finding clips
# ---------------------------------------------------------------------------


def find_mocap_dir(start: Sequence[str | os.PathLike] | None = None) -> Path | None:
    """The ``shared/mocap`` folder in or above the working directory or this package.

    ``$TERRAIN_RUNNER_MOCAP`` wins when set. Returns None when none is found.
    """
    env = os.environ.get("TERRAIN_RUNNER_MOCAP")
    if env and os.path.isdir(env):
        return Path(env)
    starts = [Path(p) for p in start] if start is not None else [Path.cwd(), Path(__file__)]
    for s in starts:
        s = s.resolve()
        for base in [s, *s.parents]:
            cand = base / "shared" / "mocap"
            if cand.is_dir():
                return cand
    return None


def list_clips(mocap_dir: str | os.PathLike) -> list[str]:
    """Every clip under ``mocap_dir``: ``.txt``/``.bvh`` files and ``.npz`` (LAAS expanded)."""
    out: list[str] = []
    for p in sorted(Path(mocap_dir).rglob("*")):
        if not p.is_file() or p.suffix.lower() not in _CLIP_SUFFIXES:
            continue
        if p.suffix.lower() == ".txt" and not _looks_like_deepmimic(p):
            continue
        if p.suffix.lower() == ".npz":
            try:
                src = loader.resolve(p)
            except InputError:
                continue
            if src.kind == loader.LAAS_NPZ:
                out += [f"{p}:{c}" for c in loader.laas_clips(p)]
                continue
        out.append(str(p))
    return out


def expand_files(files: Sequence[str]) -> list[str]:
    """Check each file (failing early, naming it); a LAAS ``.npz`` without a clip name
    stands for all of its clips."""
    out: list[str] = []
    for f in files:
        src = loader.resolve(f)
        if src.kind == loader.LAAS_NPZ and src.clip is None:
            out += [f"{src.path}:{c}" for c in loader.laas_clips(src.path)]
        else:
            out.append(f)
    return out


def _looks_like_deepmimic(p: Path) -> bool:
    try:
        with open(p, encoding="utf-8", errors="replace") as f:
            head = f.read(4096)
    except OSError:
        return False
    return '"Frames"' in head


# ---------------------------------------------------------------------------
# one clip
# ---------------------------------------------------------------------------


def evaluate(spec: str, *, progress=None) -> dict:
    """Load one clip and measure its feet; a JSON-ready dict (metres, m/s, seconds)."""
    from terrain_runner.motion.kinematics import forward_kinematics

    src = loader.resolve(spec)
    result = loader.load_clip_result(spec, progress=progress)
    if result is None:  # a saved clip: nothing to compare with
        from terrain_runner.motion.clip import MotionClip
        from terrain_runner.motion.contacts import (
            FEET,
            clip_contacts,
            contact_errors,
            kinematics_points,
        )

        clip = MotionClip.load(src.path)
        kin = forward_kinematics(clip)
        contacts = clip_contacts(kin, bodies=FEET)
        er = contact_errors(contacts, kinematics_points(kin, FEET))
        es = er
    else:
        clip = result.clip
        es = result.errors(which="source")
        er = result.errors(which="retargeted")
    ok_h = er.height_max <= MAX_HEIGHT_ERROR_M
    ok_s = er.skate_mean <= es.skate_mean + 1e-9
    return {
        "clip": src.label,
        "path": src.path,
        "format": src.kind,
        "frames": clip.n_frames,
        "fps": round(clip.fps, 3),
        "duration_s": round(clip.duration, 4),
        "mean_speed_mps": round(clip.mean_speed(), 4),
        "contact_frames": er.n_frames,
        "source": es.to_dict(),
        "retargeted": er.to_dict(),
        "height_ok": bool(ok_h),
        "skating_ok": bool(ok_s),
        "pass": bool(ok_h and ok_s),
        "seconds": round(result.seconds, 3) if result is not None else 0.0,
    }


# ---------------------------------------------------------------------------
# the table
# ---------------------------------------------------------------------------

_HEADER = (
    f"{'clip':<46} {'dur s':>6} {'m/s':>5} {'cont':>5}  "
    f"{'src h cm':>11} {'ret h cm':>11}  {'src sk':>6} {'ret sk':>6}  result"
)


def format_row(r: dict) -> str:
    s, t = r["source"], r["retargeted"]
    h = lambda e: f"{100 * e['height_mean']:4.1f}/{100 * e['height_max']:5.1f}"  # noqa: E731
    why = (
        "pass"
        if r["pass"]
        else "FAIL"
        + ("" if r["height_ok"] else " height")
        + ("" if r["skating_ok"] else " skating")
    )
    return (
        f"{r['clip'][:46]:<46} {r['duration_s']:6.2f} {r['mean_speed_mps']:5.2f} "
        f"{r['contact_frames']:5d}  {h(s):>11} {h(t):>11}  "
        f"{100 * s['skate_mean']:6.1f} {100 * t['skate_mean']:6.1f}  {why}"
    )


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    files = list(args.files)
    mocap = None
    if not files:
        mocap = Path(args.mocap_dir) if args.mocap_dir else find_mocap_dir()
        if mocap is None or not mocap.is_dir():
            raise InputError(
                args.mocap_dir or "shared/mocap",
                "no mocap folder found (give FILES or --mocap-dir, or set TERRAIN_RUNNER_MOCAP)",
            )
        files = list_clips(mocap)
        if not files:
            raise InputError(str(mocap), "holds no clips (.txt, .bvh, .npz)")
    else:
        files = expand_files(files)

    rows = []
    out = sys.stdout
    print(_HEADER, file=out)
    print(f"{'':<64}(mean/max)   (mean/max)   (cm/s)", file=out)
    bar = tqdm(files, unit="clip", disable=args.quiet, file=sys.stderr, leave=False)
    for f in bar:
        bar.set_postfix_str(os.path.basename(f)[:30])
        r = evaluate(f)
        rows.append(r)
        tqdm.write(format_row(r), file=out)
    bar.close()
    n_pass = sum(r["pass"] for r in rows)
    print(
        f"{n_pass}/{len(rows)} clips pass (contact height error max <= "
        f"{100 * MAX_HEIGHT_ERROR_M:.0f} cm, retargeted skating <= source)",
        file=out,
    )
    if args.json:
        doc = {
            "mocap_dir": str(mocap) if mocap else None,
            "criteria": {
                "max_height_error_m": MAX_HEIGHT_ERROR_M,
                "skating": "retargeted mean contact skating <= source",
            },
            "units": {"height": "m", "skate": "m/s", "duration": "s", "speed": "m/s"},
            "clips": rows,
            "all_pass": n_pass == len(rows),
        }
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=1)
    return 0 if n_pass == len(rows) else 1
