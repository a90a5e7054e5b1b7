"""Cycle-start detection on real Weizmann sequences (jumping jacks and walking).

The true starts come from the silhouette masks: the width of the lowest 30% of the mask
("leg spread") and of the whole mask. A jumping-jack cycle starts in the closed pose: in
each run of frames whose leg spread is near its minimum, the frame where the silhouette is
narrowest. A walking step starts at double support: maxima of the leg spread (a step at
the clip's ends included: the spread is padded with its minimum). A side view
silhouette cannot tell the left from the right leg forward, so walking is scored per step
(half a gait cycle); the key frames cannot tell them apart either.

Two key frames per action, both found from the masks: the first start and the frame half a
period later (arms overhead / legs passing). Detections are the aligned-curve minima that
``kfstudio detect`` uses, at least 0.75 x the key frames' cycle apart (2 x their offset).

Two inputs: real frames (Canny edges in the mask's box + 6 px, every 3rd pixel; background
edges kept: DESIGN section 7's protocol) on the three sequences that have frames, with key
frames from the same sequence and, across people, ido's walk key frames (and their mirror
images) on lyova; and silhouette contours of every actor, with key frames from one actor.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.signal import find_peaks

from ..io import open_video
from ..io.shared import read_weizmann_masks, shared_data_dir, weizmann_frames_dir
from ..model import EdgeSet
from ..shape import ChamferMatcher, OrderStructureMatcher, ShapeContextMatcher
from ..shape.edges import edges_from_image, edges_from_mask
from ..track.anchored import true_runs
from ..track.recognise import detect_strokes
from .recognition import scored

MATCHERS = {"order": lambda: OrderStructureMatcher(mode="fast"),
            "shape-context": ShapeContextMatcher, "chamfer": ChamferMatcher}
# each matcher is scored by its own cost (what ``kfstudio detect`` does by default); order
# structure also by the paper's translation residual, for comparison: worse on the jack
# silhouettes (0.89 against 0.98 by its own cost), walking, the real frames and the tennis
# renders (the report; benchmarks/recognition_rules.py)
RESIDUAL_TOO = ("order",)
FRAME_CASES = {"quick": (("eli_jack", "eli_jack"), ("ido_walk", "ido_walk")),
               "full": (("eli_jack", "eli_jack"), ("ido_walk", "ido_walk"),
                        ("lyova_walk", "lyova_walk"), ("ido_walk", "lyova_walk"))}
KEY_ACTOR = "daria"
SILHOUETTE_TARGETS = {"quick": 2, "full": None}  # None: every actor
ROI_PAD = 6  # px around the mask's box
FRAME_STEP, MASK_STEP = 3, 2


def leg_spread(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Width (T,) of the whole mask and of its lowest 30%, px."""
    width, spread = [], []
    for m in masks:
        ys, xs = np.nonzero(m)
        if len(xs) == 0:
            width.append(np.nan)
            spread.append(np.nan)
            continue
        low = ys >= ys.min() + 0.7 * (ys.max() - ys.min())
        width.append(xs.max() - xs.min())
        spread.append(xs[low].max() - xs[low].min())
    return np.asarray(width, float), np.asarray(spread, float)


def cycle_starts(masks: np.ndarray, action: str) -> np.ndarray:
    """True cycle (jack) or step (walk) starts from the masks, away from the ends."""
    width, spread = leg_spread(masks)
    lo, hi = np.nanmin(spread), np.nanmax(spread)
    if action == "jack":
        closed = spread <= lo + 0.3 * (hi - lo)
        starts = []
        for a, b in true_runs(closed):
            starts.append(a + int(np.nanargmin(width[a:b])))
    elif action == "walk":
        # padded with the smallest spread: a step at the clip's first or last frames is a
        # step (find_peaks alone cannot see a peak rise on one side only)
        padded = np.r_[lo, np.nan_to_num(spread, nan=lo), lo]
        starts, _ = find_peaks(padded, distance=6, prominence=0.3 * (hi - lo))
        starts = starts - 1
    else:
        raise ValueError(f"action must be 'jack' or 'walk', got {action!r}")
    starts = np.asarray(starts, np.int64)
    return starts[(starts >= 1) & (starts <= len(masks) - 2)]


def keyframe_pair(starts: np.ndarray) -> tuple[int, int]:
    """The first start and half the median period after it."""
    if len(starts) < 2:
        raise ValueError("need two cycle starts to place the key frames")
    return int(starts[0]), int(starts[0] + round(np.median(np.diff(starts)) / 2))


def mask_box(mask: np.ndarray, pad: int = ROI_PAD) -> tuple[int, int, int, int]:
    ys, xs = np.nonzero(mask)
    return (int(xs.min()) - pad, int(ys.min()) - pad, int(xs.max()) + pad + 1,
            int(ys.max()) + pad + 1)


def _mirror(edges: EdgeSet) -> EdgeSet:
    return edges.mirrored(0.5 * (edges.points[:, 0].min() + edges.points[:, 0].max()))


def detect_cycles(curves: np.ndarray, offset: int) -> np.ndarray:
    return detect_strokes(curves, [0, offset],
                          min_separation=max(3, int(1.5 * offset))).frames


def _curves(matcher, keys: list[list[EdgeSet]], frames: list[EdgeSet]):
    """(T, K) own cost and (T, K) translation residual of each key frame (each the minimum
    over its variants, e.g. mirrored)."""
    own = np.full((len(frames), len(keys)), np.inf)
    residual = own.copy()
    for k, variants in enumerate(keys):
        prepared = matcher.prepare_many(variants)
        for t, e in enumerate(frames):
            for m in matcher.match_many(prepared, e):
                if m:
                    own[t, k] = min(own[t, k], m.own_cost)
                    residual[t, k] = min(residual[t, k], m.distance)
    return own, residual


def _run(key_edges, target_edges, offset, starts, excluded, name, make) -> dict:
    """Rows by method label: the matcher by its own cost, and by the residual if listed in
    RESIDUAL_TOO."""
    t0 = time.perf_counter()
    own, residual = _curves(make(), key_edges, target_edges)
    ms = 1000.0 * (time.perf_counter() - t0) / len(target_edges)
    tables = {name: own, **({f"{name} residual": residual} if name in RESIDUAL_TOO else {})}
    out = {label: scored(detect_cycles(t, offset), starts.tolist(), excluded)
           for label, t in tables.items()}
    for row in out.values():
        row["ms_per_frame"] = ms
    return out


def _methods(*args) -> dict:
    out = {}
    for name, make in MATCHERS.items():
        out.update(_run(*args, name, make))
    return out


def frame_edges(name: str, masks: np.ndarray) -> list[EdgeSet]:
    with open_video(weizmann_frames_dir(name)) as video:
        n = min(len(video), len(masks))
        return [edges_from_image(video[t], mask_box(masks[t]), step=FRAME_STEP)
                for t in range(n)]


def frame_figures(quick: bool, log=print) -> dict:
    """Per case "key -> target" and matcher: P/R/F1 on real frames."""
    out = {}
    cache: dict[str, tuple] = {}
    for key_name, target in FRAME_CASES["quick" if quick else "full"]:
        for name in {key_name, target}:
            if name not in cache:
                masks = read_weizmann_masks(name)
                cache[name] = (masks, frame_edges(name, masks))
        k_masks, k_edges = cache[key_name]
        t_masks, t_edges = cache[target]
        action = target.split("_")[1]
        a, b = keyframe_pair(cycle_starts(k_masks, action))
        starts = cycle_starts(t_masks[: len(t_edges)], action)
        same = key_name == target
        variants = (lambda e: [e]) if same else (lambda e: [e, _mirror(e)])
        keys = [variants(k_edges[a]), variants(k_edges[b])]
        label = target if same else f"{key_name} -> {target} (+mirrored)"
        out[label] = {"starts": starts.tolist(), "keyframes": [a, b],
                      "methods": _methods(keys, t_edges, b - a, starts, [a] if same else [])}
        log(f"  weizmann frames {label} done")
    return out


def actors(action: str) -> list[str]:
    from scipy.io import loadmat

    data = loadmat(shared_data_dir() / "weizmann" / "mask.mat", squeeze_me=True,
                   struct_as_record=False)
    return sorted(n.split("_")[0] for n in data["original_masks"]._fieldnames
                  if n.endswith(f"_{action}"))


def silhouette_figures(quick: bool, log=print) -> dict:
    """Key frames from KEY_ACTOR's silhouettes on every actor's (mirrors included for
    walking), per action and matcher: P/R/F1 pooled over actors and per actor."""
    out = {}
    limit = SILHOUETTE_TARGETS["quick" if quick else "full"]
    for action in ("jack", "walk"):
        key_masks = read_weizmann_masks(f"{KEY_ACTOR}_{action}")
        a, b = keyframe_pair(cycle_starts(key_masks, action))
        kedges = [edges_from_mask(key_masks[f], step=MASK_STEP) for f in (a, b)]
        if action == "walk":
            keys = [[e, edges_from_mask(key_masks[f][:, ::-1], step=MASK_STEP)]
                    for e, f in zip(kedges, (a, b), strict=True)]
        else:
            keys = [[e] for e in kedges]
        people = actors(action)[:limit] if limit else actors(action)
        per = {}
        for person in people:
            masks = read_weizmann_masks(f"{person}_{action}")
            starts = cycle_starts(masks, action)
            edges = [edges_from_mask(m, step=MASK_STEP) for m in masks]
            excluded = [a] if person == KEY_ACTOR else []
            per[person] = _methods(keys, edges, b - a, starts, excluded)
        pooled = {m: pool([per[p][m] for p in per]) for m in next(iter(per.values()))}
        out[action] = {"key_actor": KEY_ACTOR, "keyframes": [a, b], "pooled": pooled,
                       "per_actor": per}
        log(f"  weizmann silhouettes {action} done ({len(people)} actors)")
    return out


def pool(rows: list[dict]) -> dict:
    """Precision/recall/F1 over the sum of hits, detections and true events."""
    hits = sum(r["hits"] for r in rows)
    found = sum(r["found"] for r in rows)
    truth = sum(r["truth"] for r in rows)
    p = hits / found if found else 0.0
    r = hits / truth if truth else 0.0
    times = [x["ms_per_frame"] for x in rows if "ms_per_frame" in x]
    return {"precision": p, "recall": r, "f1": 2 * p * r / (p + r) if p + r else 0.0,
            "hits": hits, "found": found, "truth": truth,
            "ms_per_frame": float(np.mean(times)) if times else None}
