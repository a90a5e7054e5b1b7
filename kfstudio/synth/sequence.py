"""A rendered sequence folder (video.mp4, truth.json, masks.npz) from a motion and a seed:
what ``kfstudio synth`` writes, callable without the command line."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ..io.sequence import write_sequence
from ..io.truth import Truth
from .motion import SKELETON, Motion, join_motions, procedural_tennis, retarget_penn
from .render import RenderOptions, render_sequence

FPS = 25.0


def slowed(moves: Motion, slow: float) -> Motion:
    """The motion played at ``slow`` x its speed: 1 / slow times as many frames, joints
    interpolated between the original ones, events moved."""
    src = np.arange(len(moves.joints))
    n = int(np.floor((len(src) - 1) / slow)) + 1
    t = np.arange(n) * slow
    joints = np.stack([np.column_stack([np.interp(t, src, moves.joints[:, j, c])
                                        for c in range(2)])
                       for j in range(moves.joints.shape[1])], axis=1)
    events = tuple((int(np.ceil(f / slow)), name) for f, name in moves.events
                   if f / slow < n)
    return replace(moves, joints=joints, events=events)


def penn_motion(motion: str, height: float, centre) -> tuple[Motion, list[int], list[str]]:
    """"penn:ID" or "penn:ID+ID+..." (Penn Action strokes retargeted, one after the other,
    each padded by its first and last pose and blended into the next): the motion, the ids
    and their actions. A tennis stroke's player holds a racket, a golf swing's (ids
    789-954) a club; the two do not mix in one motion. Needs the shared data
    (``DataMissing``)."""
    from ..io.shared import read_penn

    try:
        ids = [int(x) for x in motion[len("penn:"):].split("+")]
    except ValueError:
        raise ValueError(f"motion penn:ID[+ID...] needs numbers, got {motion!r}") from None
    moves, actions = [], []
    for seq_id in ids:
        penn = read_penn(seq_id)
        label = {"tennis_serve": "serve_start", "golf_swing": "swing_start"}.get(
            penn.action, "forehand_start")
        moves.append(retarget_penn(penn.joints, height=height, centre=centre, label=label))
        actions.append(penn.action)
    return join_motions(moves), ids, actions


def make_sequence(out, *, seconds: float = 10.0, seed: int = 0, motion: str = "procedural",
                  size: tuple[int, int] = (480, 360), strokes: list[str] | None = None,
                  pan: float = 30.0, jitter: float = 0.5, noise: float = 3.0,
                  slow: float = 1.0, progress: bool = True) -> Truth:
    """Render and write a sequence; its truth.

    ``motion``: "procedural" (standby and ``strokes``, e.g. ["forehand", "backhand"];
    default random) or "penn:ID" (a Penn Action stroke retargeted; "penn:ID+ID+..." several
    one after the other; needs the shared data, else ``DataMissing``). The seed decides the
    strokes, clothes, court clutter and noise.
    ``slow``: slow motion, e.g. 0.3 plays the motion at 0.3x (every frame advances 0.3 of a
    frame's time, at the same frame rate; a procedural clip keeps ``seconds``, a Penn
    stroke lasts 1 / slow times as long).
    """
    if not 0.05 <= slow <= 1.0:
        raise ValueError(f"slow must be in [0.05, 1], got {slow}")
    if seconds <= 0:
        raise ValueError(f"seconds must be > 0, got {seconds}")
    w, h = size
    height, centre = 0.55 * h, (w / 2, 0.55 * h)
    rng = np.random.default_rng(seed)
    if motion == "procedural":
        moves = procedural_tennis(seconds * slow, rng, height=height, centre=centre,
                                  strokes=strokes)
        source = {"kind": "synthetic", "motion": "procedural", "seed": seed}
    elif motion.startswith("penn:"):
        moves, ids, actions = penn_motion(motion, height, centre)
        source = {"kind": "synthetic", "motion": f"penn:{'+'.join(map(str, ids))}",
                  "action": actions[0] if len(set(actions)) == 1 else actions, "seed": seed}
    else:
        raise ValueError(f"motion must be procedural or penn:ID, got {motion!r}")
    if slow != 1.0:
        moves = slowed(moves, slow)
    options = RenderOptions(width=w, height=h, pan_px=pan, jitter_px=jitter, noise=noise,
                            person_height=height)
    frames = render_sequence(moves, options, seed)
    if progress:
        from tqdm import tqdm

        frames = tqdm(frames, total=len(moves.joints), desc="render", unit="frame")
    return write_sequence(Path(out), frames, fps=FPS, size=(w, h), joint_names=SKELETON.joints,
                          edges=SKELETON.edges, events=moves.events, source=source)
