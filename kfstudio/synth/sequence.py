"""A rendered sequence folder (video.mp4, truth.json, masks.npz) from a motion and a seed:
what ``kfstudio synth`` writes, callable without the command line."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io.sequence import write_sequence
from ..io.truth import Truth
from .motion import SKELETON, procedural_tennis, retarget_penn
from .render import RenderOptions, render_sequence

FPS = 25.0


def make_sequence(out, *, seconds: float = 10.0, seed: int = 0, motion: str = "procedural",
                  size: tuple[int, int] = (480, 360), strokes: list[str] | None = None,
                  pan: float = 30.0, jitter: float = 0.5, noise: float = 3.0,
                  progress: bool = True) -> Truth:
    """Render and write a sequence; its truth.

    ``motion``: "procedural" (standby and ``strokes``, e.g. ["forehand", "backhand"];
    default random) or "penn:ID" (a Penn Action stroke retargeted; needs the shared data,
    else ``DataMissing``). The seed decides the strokes, clothes, court clutter and noise.
    """
    w, h = size
    height, centre = 0.55 * h, (w / 2, 0.55 * h)
    rng = np.random.default_rng(seed)
    if motion == "procedural":
        moves = procedural_tennis(seconds, rng, height=height, centre=centre, strokes=strokes)
        source = {"kind": "synthetic", "motion": "procedural", "seed": seed}
    elif motion.startswith("penn:"):
        from ..io.shared import read_penn

        try:
            seq_id = int(motion[5:])
        except ValueError:
            raise ValueError(f"motion penn:ID needs a number, got {motion!r}") from None
        penn = read_penn(seq_id)
        label = "serve_start" if "serve" in penn.action else "forehand_start"
        moves = retarget_penn(penn.joints, height=height, centre=centre, label=label)
        source = {"kind": "synthetic", "motion": f"penn:{penn.seq_id}", "action": penn.action,
                  "seed": seed}
    else:
        raise ValueError(f"motion must be procedural or penn:ID, got {motion!r}")
    options = RenderOptions(width=w, height=h, pan_px=pan, jitter_px=jitter, noise=noise,
                            person_height=height)
    frames = render_sequence(moves, options, seed)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, total=len(moves.joints), desc="render", unit="frame")
    return write_sequence(Path(out), frames, fps=FPS, size=(w, h), joint_names=SKELETON.joints,
                          edges=SKELETON.edges, events=moves.events, source=source)
