"""The library's fit to a video: agreeing pairs from the matcher's own cost, against a plain
reference on random inputs, and on real golf swings (own key frames fit by agreement,
another golfer's by look)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from kfstudio.model import EdgeSet, Keyframe, Library, Skeleton
from kfstudio.track.fit import (
    FIT_PAIRS,
    confidence_factor,
    keyframe_pairs,
    library_fit,
)


def _library(rng, halves) -> Library:
    sk = Skeleton.person()
    ks = []
    for i, half in enumerate(halves):
        n = int(rng.integers(5, 200))
        edges = EdgeSet(rng.uniform(0, 100, (n, 2)), rng.uniform(0, np.pi, n))
        ks.append(Keyframe(f"k{i}", half, "v.mp4", i, (0, 0, 100, 100), edges,
                           np.zeros((14, 3)), tuple(np.zeros(0, np.int64) for _ in range(14))))
    return Library(sk, tuple(ks))


def _reference(own, n_edges, library):
    """Per frame, for every half, the most agreeing pairs of its key frames, looped."""
    col = {"upper": [0], "lower": [1], "whole": [0, 1]}
    out = {}
    for half in ("upper", "lower", "whole"):
        idx = [i for i, k in enumerate(library.keyframes) if k.half == half]
        if not idx:
            continue
        best = []
        for t in range(len(own)):
            side = sum(n_edges[t, c] for c in col[half])
            values = [0.0]
            for i in idx:
                c = own[t, i]
                if np.isfinite(c):
                    pairs = min(side, len(library.keyframes[i].edges))
                    values.append(min(max(1 - c, 0), 1) * pairs)
            best.append(max(values))
        out[half] = np.array(best)
    return out


@pytest.mark.parametrize("seed", range(6))
def test_agreeing_pairs_against_a_plain_loop(seed):
    rng = np.random.default_rng(seed)
    halves = list(rng.choice(["upper", "lower", "whole"], size=int(rng.integers(1, 6))))
    lib = _library(rng, halves)
    n = 40
    own = rng.uniform(-0.1, 1.2, (n, len(halves)))
    own[rng.random(own.shape) < 0.1] = np.inf
    n_edges = rng.integers(0, 300, (n, 2))
    fit = library_fit(own, n_edges, lib)
    ref = _reference(own, n_edges, lib)
    assert set(fit.per_half) == set(ref)
    for half in ref:
        np.testing.assert_allclose(fit.per_half[half], ref[half], atol=1e-9)
    best = np.max(np.stack(list(ref.values())), axis=0)
    np.testing.assert_allclose(fit.per_frame, np.minimum(best / FIT_PAIRS, 1))
    assert fit.share == pytest.approx(np.mean(best >= FIT_PAIRS))
    for i in range(len(halves)):
        one = Library(lib.skeleton, (lib.keyframes[i],))
        np.testing.assert_allclose(keyframe_pairs(own, n_edges, lib, i),
                                   _reference(own[:, [i]], n_edges, one)[halves[i]])


def test_verdicts_and_messages():
    rng = np.random.default_rng(1)
    lib = _library(rng, ["upper"])
    lib = Library(lib.skeleton, (replace(lib.keyframes[0], edges=EdgeSet(
        rng.uniform(0, 100, (150, 2)), rng.uniform(0, np.pi, 150))),))
    n_edges = np.full((100, 2), 150)
    agree = np.zeros((100, 1))
    agree[:30] = 0.1  # 15 agreeing pairs on 30 frames
    fit = library_fit(1 - agree, n_edges, lib)
    assert fit.verdict == "fits" and fit.share == pytest.approx(0.3) and fit.fits
    agree[15:] = 0.0
    fit = library_fit(1 - agree, n_edges, lib)
    assert fit.verdict == "fits in part" and "in part" in fit.message()
    fit = library_fit(np.ones((100, 1)), n_edges, lib)
    assert fit.verdict == "does not fit" and not fit.fits
    assert "mark one or two key frames" in fit.message() and "0%" in fit.message()
    np.testing.assert_allclose(confidence_factor([0, 0.5, 1, 2]), [0.5, 0.75, 1, 1])
    with pytest.raises(ValueError, match="no key frames"):
        library_fit(np.ones((3, 0)), np.ones((3, 2)), Library(lib.skeleton, ()))


@pytest.mark.slow
@pytest.mark.shared_data
def test_a_golf_swing_fits_own_and_another_golfers_key_frames(shared_data, tmp_path):
    """Own key frames fit by the matcher's agreeing pairs; another golfer's by the look of
    the regions alone (track.appearance), while its key frames agree nowhere:
    ``detect`` still reports nothing from them (the matcher's minima are noise there)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from cross_person import golf_library

    from kfstudio.analysis import analyse, track
    from kfstudio.detection import detect
    from kfstudio.io.shared import read_golf_swing

    target = read_golf_swing(1)
    verdicts = {}
    for lib_no in (1, 2):
        lib = golf_library(lib_no, tmp_path)
        a = analyse(target.video, lib, workers=2, cache_dir=str(tmp_path / "cache"))
        t = track(a, lib, workers=2)
        verdicts[lib_no] = t.meta["fit"]["verdict"]
        found = detect(a, lib, "upper_top")
        if lib_no == 2:  # no key frame agrees: no detection, every minimum left out as noise
            assert found["detections"] == [] and found["rejected"]
            assert np.median(a.appearance.min(axis=1)) > 0.2  # another person's look
    assert verdicts == {1: "fits", 2: "fits"}  # 2: by look, on 64 % of the frames
