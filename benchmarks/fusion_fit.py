"""The temporal fusion's spreads fitted on tuning clips, checked on held-out ones.

With own key frames, on real clips (the sample; Pose2Sim cam01 panned; golf swing 1 of
../shared/data, all tuned on) the matched joints' errors and the anchored motion tracks'
errors against the reference are collected with their evidence (``kfstudio.track.spread``,
``kfstudio.track.anchored``), the two spread models are fitted (Student-t likelihood,
``spread.fit_log_variance``) and printed, to be written into ``track.temporal``
(TRACK_COEFFICIENTS, MATCHED_COEFFICIENTS), and the spread of the line between two anchors
(``track.anchored.interpolated``) from the reference joints taken as anchors every 2-30
frames (INTERP_COEFFICIENTS). Then every clip, held-out ones too (golf swings 2 and 3,
Pose2Sim cam02 / cam03 panned, render 21 panned), is tracked with the default fusion (the
anchored tracks and the line with the fitted spreads), the same with the fitted matched
spread too, without the line, the fusion of before (neither) and anchored Lucas-Kanade,
and upper-body PCK@0.2 (PCK@0.1) printed.

    .venv/bin/python benchmarks/fusion_fit.py [--quick]   # ~15 min on 2 cores cold
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from kfstudio.analysis import analyse, track
from kfstudio.evaluation.cases import Case, camera_motion_cases, sample_case
from kfstudio.evaluation.tracking import own_anchors
from kfstudio.io.video import open_video
from kfstudio.model import PROVENANCE
from kfstudio.track.anchored import (
    anchored_tracks,
    interpolated,
    interpolation_features,
    track_features,
)
from kfstudio.track.baselines import anchored_lucas_kanade
from kfstudio.track.metrics import pck
from kfstudio.track.spread import fit_log_variance, matched_features
from kfstudio.track.temporal import FusionConfig

TUNING = ("sample", "golf swing 1", "pose2sim cam01 panned")


def golf_cases(work: Path) -> list[Case]:
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from cross_person import golf_library

    from kfstudio.io.shared import DataMissing, read_golf_swing

    out = []
    for n in (1, 2, 3):
        try:
            swing = read_golf_swing(n)
        except DataMissing:
            return out
        out.append(Case(f"golf swing {n}", swing.video, swing.truth, golf_library(n, work),
                        "4 own key frames at the phase starts",
                        (0, *sorted(swing.phases.values())), tuned_on=n == 1))
    return out


def evidence(case: Case, cache: str, workers: int):
    """Matched features and errors, anchored-track features and errors (x the height)."""
    lib = case.library
    a = analyse(case.video, lib, workers=workers, cache_dir=cache)
    pre = track(a, lib, fuse=False, workers=workers)
    heights = np.maximum(a.boxes[:, 3] - a.boxes[:, 1], 1.0)
    r = a.results
    f_m = matched_features(r.distances, r.own_costs, r.n_edges, r.joints, lib,
                           np.asarray(pre.chosen), pre.halves, pre.joints, heights)
    truth = case.truth.joints
    seen = truth[:, :, 2] > 0
    frames = case.scored_frames()
    keep = np.zeros(len(truth), bool)
    keep[frames] = True
    matched = (pre.provenance == PROVENANCE.index("matched")) & seen & keep[:, None]

    def err(points):
        return np.hypot(*(points[:, :, :2] - truth[:, :, :2]).transpose(2, 0, 1)) \
            / heights[:, None]

    anchor = np.isin(pre.provenance, [PROVENANCE.index("keyframe"), PROVENANCE.index("user")])

    with open_video(case.video) as video:
        tracks = anchored_tracks(lambda a, b: (video[i] for i in range(a, b)), anchor,
                                 pre.joints[:, :, :2].astype(np.float64), heights,
                                 FusionConfig(), reach=FusionConfig().track_frames)
    m_x, m_e = f_m[matched], err(pre.joints)[matched]
    t_x, t_e = [], []
    for tr in tracks:
        on = matched & np.isfinite(tr.gap)
        t_x.append(track_features(tr)[on])
        t_e.append(err(np.nan_to_num(tr.points))[on])
    return a, (m_x, m_e), (np.concatenate(t_x), np.concatenate(t_e))


LINE_GAPS = (2, 3, 5, 8, 12, 20, 30)  # anchors this many frames apart (at most track_frames)


def line_evidence(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """The line between anchors (``track.anchored.interpolated``): its features and errors
    (x the region's height) with the reference's joints as anchors every g frames of
    LINE_GAPS, from several first frames (the clip's own 4 key frames give few short gaps;
    the correction loop's corrections come a few frames apart)."""
    truth = case.truth
    pos = truth.joints[:, :, :2].astype(np.float64)
    seen = truth.joints[:, :, 2] > 0
    heights = np.maximum(truth.boxes[:, 3] - truth.boxes[:, 1], 1.0)
    xs, es = [], []
    for g in LINE_GAPS:
        for first in range(0, g, max(1, g // 3)):
            anchors = np.zeros(seen.shape, bool)
            anchors[first::g] = True
            line = interpolated(anchors & seen, pos, heights, FusionConfig().track_frames)
            on = np.isfinite(line.nearness) & seen
            xs.append(interpolation_features(line)[on])
            es.append((np.hypot(*(line.points - pos).transpose(2, 0, 1)) / heights[:, None])[on])
    return np.concatenate(xs), np.concatenate(es)


def scores(case: Case, joints) -> tuple[float, float]:
    f = case.scored_frames()
    t = case.truth
    up = case.library.skeleton.upper
    return (pck(joints[f], t.joints[f], t.boxes[f], 0.2, up),
            pck(joints[f], t.joints[f], t.boxes[f], 0.1, up))


def confidence_rank(case: Case, t) -> float:
    """Spearman's rank correlation of the matched joints' confidence with their error."""
    from scipy.stats import spearmanr

    f = case.scored_frames()
    err = np.hypot(*(t.joints[f, :, :2] - case.truth.joints[f, :, :2]).transpose(2, 0, 1))
    on = (t.provenance[f] == PROVENANCE.index("matched")) & (case.truth.joints[f, :, 2] > 0)
    return float(spearmanr(t.joints[f, :, 3][on], err[on]).statistic)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tuning clips only")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache", default=None, help="results cache folder (default: a temp one)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work, cache = Path(tmp), args.cache or str(Path(tmp) / "cache")
        cases = [sample_case(work, False), *golf_cases(work)]
        cases += camera_motion_cases(work, False)
        if args.quick:
            cases = [c for c in cases if c.name in TUNING]
        found, lines = {}, {}
        for case in cases:
            found[case.name] = evidence(case, cache, args.workers)
            lines[case.name] = line_evidence(case)
            print(f"collected {case.name}", flush=True)
        tuned = [found[n] for n in TUNING if n in found]
        m = fit_log_variance(np.concatenate([x[1][0] for x in tuned]),
                             np.concatenate([x[1][1] for x in tuned]))
        a = fit_log_variance(np.concatenate([x[2][0] for x in tuned]),
                             np.concatenate([x[2][1] for x in tuned]), rising=(1, 2))
        tuned_lines = [lines[n] for n in TUNING if n in lines]
        line = fit_log_variance(np.concatenate([x[0] for x in tuned_lines])[::5],
                                np.concatenate([x[1] for x in tuned_lines])[::5],
                                rising=(1, 2, 3))
        print(f"MATCHED_COEFFICIENTS = {tuple(np.round(m, 3).tolist())}")
        print(f"TRACK_COEFFICIENTS = {tuple(np.round(a, 3).tolist())}")
        print(f"INTERP_COEFFICIENTS = {tuple(np.round(line, 3).tolist())}")
        default = FusionConfig(track_coefficients=tuple(a), interp_coefficients=tuple(line))
        configs = {"default": default,  # the anchored tracks, the matched spread fixed
                   "+ matched spread": replace(default, matched_coefficients=tuple(m)),
                   "no line": replace(default, interp_coefficients=None),
                   "before": replace(default, track_coefficients=None,
                                     interp_coefficients=None)}
        print(f"\n{'clip':26s} " + " ".join(f"{k:>15s}" for k in (*configs, "anchored LK"))
              + "   upper PCK@0.2 (PCK@0.1)")
        wins, rank = 0, {}
        for case in cases:
            an = found[case.name][0]
            tracks = {label: track(an, case.library, fusion=cfg, workers=args.workers)
                      for label, cfg in configs.items()}
            row = {label: scores(case, t.joints) for label, t in tracks.items()}
            rank[case.name] = {label: confidence_rank(case, t) for label, t in tracks.items()}
            with open_video(case.video) as video:
                row["alk"] = scores(case, anchored_lucas_kanade(iter(video), own_anchors(case)))
            wins += all(row["default"][i] >= row["alk"][i] - 1e-9 for i in (0, 1))
            tag = "tuned" if case.name in TUNING else "held out"
            print(f"{case.name:26s} " + " ".join(f"  {v[0]:.3f} ({v[1]:.3f})"
                                                 for v in row.values()) + f"   {tag}",
                  flush=True)
        print(f"default >= anchored LK at both PCKs on {wins} of {len(cases)} clips")
        print("\nrank correlation of joint confidence with error (matched joints; more "
              "negative: the confidence says more)")
        for name, r in rank.items():
            print(f"{name:26s} " + " ".join(f"{k} {v:+.2f}" for k, v in r.items()))


if __name__ == "__main__":
    main()
