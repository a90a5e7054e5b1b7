"""``kfstudio learn``: the localisation parameters from ground-truth sequences."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from .analysis import analyse, phase_library, track
from .io.library import read_library
from .io.shared import penn_to_person
from .io.truth import read_truth
from .model import PROVENANCE
from .track.config import LocaliseConfig
from .track.learn import (
    fit_outlier_mixture,
    link_residuals,
    nearest_key_poses,
    stroke_key_frames,
    summarise_links,
)
from .track.pipeline import PipelineOptions


def sequence_evidence(folder, workers: int = 1, cache_dir=None):
    """Link residuals and transfer errors (in box heights) of one ground-truth folder
    (video.mp4, truth.json, masks.npz; library.kfl, or key frames at four stroke phases)."""
    folder = Path(folder)
    truth = read_truth(folder / "truth.json")
    lib_path = folder / "library.kfl"
    masks = folder / "masks.npz"
    library = (read_library(lib_path) if lib_path.exists() else
               phase_library(folder / "video.mp4", folder / "truth.json",
                             masks if masks.exists() else None))
    analysis = analyse(folder / "video.mp4", library, PipelineOptions(prune=True),
                       workers=workers, cache_dir=cache_dir)
    t = track(analysis, library, level="prune")
    sk = library.skeleton
    heights = np.maximum(analysis.boxes[:, 3] - analysis.boxes[:, 1], 1.0)
    residuals, errors, areas = [], [], []
    for h, half in enumerate(t.halves):
        ok = t.chosen[:, h] >= 0
        ref = np.stack([library.keyframes[c].joints for c in t.chosen[ok, h]])
        key_h = np.array([library.keyframes[c].box[3] - library.keyframes[c].box[1]
                          for c in t.chosen[ok, h]])
        res = link_residuals(truth.joints[ok], ref, heights[ok] / key_h, sk)
        ids = set(sk.upper if half == "upper" else sk.lower if half == "lower" else range(14))
        residuals.append({k: v for k, v in res.items() if sk.index(k) in ids})
    matched = (t.provenance == PROVENANCE.index("matched")) & (truth.joints[..., 2] > 0)
    e = (t.joints[..., :2] - truth.joints[..., :2]) / heights[:, None, None]
    errors.append(e[matched])
    areas.append(np.median((analysis.boxes[:, 2] - analysis.boxes[:, 0]) / heights))
    return residuals, np.concatenate(errors), float(np.median(areas))


def penn_evidence(seq_ids) -> list[dict]:
    """Link residuals of real Penn Action strokes against four key poses of the same stroke."""
    from .io.shared import read_penn
    from .model import Skeleton

    sk = Skeleton.person()
    out = []
    for seq in seq_ids:
        p = read_penn(seq)
        joints = penn_to_person(p.joints, p.visibility, sk)
        keys = stroke_key_frames(len(joints))
        nearest = nearest_key_poses(joints, keys)
        out.append(link_residuals(joints, joints[nearest], np.ones(len(joints)), sk))
    return out


def learn_params(folders, penn_ids=(), base: LocaliseConfig | None = None, workers: int = 1,
                 cache_dir=None, progress: Callable[[str], None] | None = None):
    """(LocaliseConfig, what was learnt from) fitted on ground-truth folders and Penn ids."""
    base = base or LocaliseConfig()
    residuals, errors, areas = [], [], []
    for f in folders:
        if progress:
            progress(f"matching {f}")
        r, e, a = sequence_evidence(f, workers, cache_dir)
        residuals += r
        errors.append(e)
        areas.append(a)
    if penn_ids:
        if progress:
            progress(f"{len(penn_ids)} Penn Action strokes")
        residuals += penn_evidence(penn_ids)
    if not residuals:
        raise ValueError("nothing to learn from: give ground-truth folders or Penn Action ids")
    sigma, delta, counts = summarise_links(residuals)
    learnt = {"folders": [str(f) for f in folders], "penn_ids": list(map(int, penn_ids)),
              "links": counts}
    cfg = replace(base, link_sigma=sigma, link_delta=delta)
    if errors:
        gamma, rho = fit_outlier_mixture(np.concatenate(errors), float(np.median(areas)))
        cfg = replace(cfg, gamma=round(gamma, 4), rho=round(min(rho, 0.5), 4))
        learnt["errors"] = int(sum(len(e) for e in errors))
    return cfg, learnt
