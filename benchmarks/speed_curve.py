"""Accuracy against speed: every K-th frame tracked (``kfstudio.preview``, the frames between
filled in) for K = 1 (the full default run, cold), 2, 3, 4 and 8.

On the sample (with forehand-start detection, F1 at +/- 3 frames, the key frames' own stroke
left out as in the accuracy report), Pose2Sim cam01 panned, render 21 panned and, with
../shared/data, golf swings 1-3 and Pose2Sim cam02 / cam03 panned (own key frames): ms per
frame and upper-body PCK@0.2 per K, and the default the issue's rule picks: the fastest K
whose PCK@0.2 is within 0.005 of K = 1's on every clip and whose detection F1 is K = 1's.

    .venv/bin/python benchmarks/speed_curve.py [--every 1 2 3 4 8]   # ~25 min on 2 cores

``--settings NAME=VALUE ...``: besides the steps, the full run (K = 1) with one setting of
the method changed per entry, e.g. ``particles=100`` (the chain filter's particles per
joint, ``LocaliseConfig``), ``body_particles=100`` (the head/body filter's),
``detect_stride=5`` (the person finder on every 5th frame before the first anchor and
after the last, ``RegionConfig``; ``detect_stride_between`` between them),
``options.rho=0.125`` (the frame's subset sampling rate; plain ``rho`` is refused, since
``LocaliseConfig.rho`` is the chain filter's outlier share) or ``radius_fraction=0.15``
(the locality radius x the key frames' height; both ``PipelineOptions``, the
order-structure matcher's), or several
at once (``detect_stride=10,body_particles=100``); the rule is applied to them the same way
(within 0.005 of the default on every clip, the sample's F1 unchanged).

    .venv/bin/python benchmarks/speed_curve.py --every 1 --settings particles=100 particles=75
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from dataclasses import fields, replace
from pathlib import Path

from kfstudio.analysis import analyse, track
from kfstudio.detection import detect
from kfstudio.evaluation.cases import Case, camera_motion_cases, sample_case
from kfstudio.evaluation.recognition import key_stroke_starts, scored
from kfstudio.preview import preview
from kfstudio.track.config import LocaliseConfig
from kfstudio.track.metrics import pck
from kfstudio.track.pipeline import PipelineOptions
from kfstudio.track.region import RegionConfig
from kfstudio.track.temporal import FusionConfig


def golf(work: Path) -> list[Case]:
    sys.path.insert(0, str(Path(__file__).parent))
    from fusion_fit import golf_cases

    return golf_cases(work)


KINDS = {"config": LocaliseConfig, "region": RegionConfig, "options": PipelineOptions,
         "fusion": FusionConfig}


def parse_setting(text: str) -> tuple[str, dict]:
    """"name=value[,name=value...]" -> (the label, the keyword arguments of ``run``:
    ``config``, ``region``, ``options`` and ``fusion``). A name that is a field of more than
    one of them (``rho``: the chain filter's outlier share and the matcher's subset sampling;
    ``prune_tolerance``) must say which: ``options.rho``, ``config.rho``. The value
    ``none`` turns off a setting that may be None (``interp_coefficients=none``: the fusion
    without the line between anchors)."""
    made = {kind: cls() for kind, cls in KINDS.items()}
    for part in text.split(","):
        name, _, value = part.partition("=")
        kind, dot, field = name.rpartition(".")
        owners = [k for k, base in made.items() if field in {f.name for f in fields(base)}
                  and (not dot or k == kind)]
        if dot and kind not in made:
            raise SystemExit(f"unknown setting {name!r}: {kind!r} is not one of "
                             f"{', '.join(made)}")
        if not owners:
            raise SystemExit(f"unknown setting {name!r}: not a field of LocaliseConfig, "
                             "RegionConfig, PipelineOptions or FusionConfig")
        if len(owners) > 1:
            raise SystemExit(f"ambiguous setting {name!r}: a field of "
                             f"{' and '.join(KINDS[k].__name__ for k in owners)}; write "
                             f"{' or '.join(f'{k}.{field}' for k in owners)}")
        base = made[owners[0]]
        now = getattr(base, field)
        if value.lower() == "none":
            made[owners[0]] = replace(base, **{field: None})
        elif isinstance(now, tuple) or now is None:  # coefficients: c0:c1:c2
            made[owners[0]] = replace(base, **{field: tuple(float(v) for v in value.split(":"))})
        else:
            made[owners[0]] = replace(base, **{field: type(now)(value)})
    return text, made


def run(case: Case, every: int, workers: int, work: Path, config: LocaliseConfig | None = None,
        region: RegionConfig | None = None, options: PipelineOptions | None = None,
        fusion: FusionConfig | None = None):
    """(analysis, track, seconds) of the case at step ``every`` (1: the full run), with
    ``config``, ``region`` and ``options`` in place of the defaults."""
    t0 = time.perf_counter()
    if every == 1:
        a = analyse(case.video, case.library, options, workers=workers, cache_dir=None,
                    config=config, region=region)
        t = track(a, case.library, workers=workers, config=config, fusion=fusion)
    else:
        a, t = preview(case.video, case.library, every, workers=workers)
    return a, t, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, nargs="+", default=[1, 2, 3, 4, 8])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--settings", nargs="*", default=[],
                    help="full runs with one setting changed, e.g. particles=100")
    args = ap.parse_args()
    settings = [parse_setting(s) for s in args.settings]
    steps: list = sorted(set(args.every) | {1}) + [label for label, _ in settings]
    changed = dict(settings)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        cases = [sample_case(work, False), *golf(work), *camera_motion_cases(work, False)]
        pcks: dict[str, dict[int, float]] = {}
        f1s: dict[int, float] = {}
        print("clip, then per K: ms/frame, upper PCK@0.2 (PCK@0.1)", flush=True)
        for case in cases:
            f = case.scored_frames()
            up = case.library.skeleton.upper
            cells = []
            for k in steps:
                if k in changed:
                    a, t, seconds = run(case, 1, args.workers, work, **changed[k])
                else:
                    a, t, seconds = run(case, k, args.workers, work)
                score = pck(t.joints[f], case.truth.joints[f], case.truth.boxes[f], 0.2, up)
                fine = pck(t.joints[f], case.truth.joints[f], case.truth.boxes[f], 0.1, up)
                pcks.setdefault(case.name, {})[k] = score
                label = k if k in changed else f"K={k}"
                cells.append(f"{label}: {1000 * seconds / case.truth.n_frames:.0f} ms, "
                             f"{score:.3f} ({fine:.3f})")
                if case.name == "sample":
                    found = [d["frame"] for d in detect(a, case.library)["detections"]]
                    events = [int(e) for e in case.truth.event_frames("forehand_start")]
                    f1s[k] = scored(found, events, key_stroke_starts(case, "forehand_start"))[
                        "f1"]
                    cells[-1] += f", F1 {f1s[k]:.2f}"
            print(f"{case.name}: " + "; ".join(cells), flush=True)
        ok = [k for k in steps
              if all(p[k] >= p[1] - 0.005 for p in pcks.values()) and f1s.get(k) == f1s.get(1)]
        fastest = max(k for k in ok if k not in changed)
        print(f"the rule's default: K = {fastest} (steps that keep every clip within 0.005 "
              f"and the sample's F1: {[k for k in ok if k not in changed]}); settings that "
              f"keep them: {[k for k in ok if k in changed] or 'none'}")


if __name__ == "__main__":
    main()
