"""Every parameter of robust joint localisation (paper section 5), in one place.

Defaults were set by hand on a rendered training sequence (seed 7, not the sample);
``kfstudio learn`` estimates sigma_k, delta_k, gamma and rho from ground truth and writes
them to a JSON file that ``kfstudio track --params`` reads.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

LEVELS = ("transfer", "prune", "chain", "full")
# the first pass (kfstudio.preview) tracks every k-th frame, k at least PREVIEW_EVERY and
# large enough that about PREVIEW_FRAMES frames are tracked: its time stays a few seconds
# whatever the video's length (the sample's 750 frames: every 16th, 4.3 s on 2 cores with
# upper-body PCK@0.2 0.914, against 7.6 s and 0.920 for every 8th; docs/accuracy.md)
PREVIEW_EVERY = 8
PREVIEW_FRAMES = 48


def preview_every(n_frames: int) -> int:
    """The first pass's step for a video of ``n_frames``."""
    return max(PREVIEW_EVERY, math.ceil(n_frames / PREVIEW_FRAMES))

# what each level adds on top of the one before it
LEVEL_HELP = {
    "transfer": "joints moved by the robust local translation of their support points only",
    "prune": "+ head/body particle tracker; V pruned by the tracked quadrangles",
    "chain": "+ chain prior (Scaled Prismatic Model) with backward-simulation smoothing",
    "full": "+ colour patches at the joints",
}


def check_level(level: str) -> str:
    if level not in LEVELS:
        raise ValueError(f"unknown localisation level {level!r}; choose from {LEVELS}")
    return level


INT_FIELDS = ("seed", "body_particles", "particles", "draws")
INT_MAX = 100_000  # particles and draws beyond this would not fit in memory
SEED_MAX = 2**31 - 1


def _real(v) -> bool:
    """A finite number >= 0 (not a bool, not a string)."""
    return (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            and v >= 0)


@dataclass(frozen=True)
class LocaliseConfig:
    """Particle counts, priors and likelihood parameters (lengths are x the box height of
    the frame's region of interest unless said otherwise).

    Attributes:
        seed: seeds every particle filter (per frame: seed + frame index).
        body_particles: particles of each head/body quadrangle filter (100: as accurate as
            200 on every clip of the speed curve, docs/accuracy.md).
        body_walk: random-walk sd of the quadrangles per frame: translation (x box height),
            log scale, rotation (rad).
        body_reinit: share of the quadrangle particles drawn around the coarse localisation
            of the frame, so that a lost tracker recovers.
        body_temperature: the colour template likelihood is exp(-SSD / temperature), SSD the
            mean squared RGB difference in [0, 1] units.
        body_fit: a quadrangle is trusted in a frame only where the SSD of its estimate is
            at most this, and in a video only where the median frame's is; elsewhere it
            is not reported and V is not pruned with it. The template is one person's
            colours: on a player in other clothes the filter follows nothing (its
            estimate sits 0.07-0.7 x the person's height from the true head and body)
            and pruning with it removes the true pairs (own cost about 1, no match).
            Measured (benchmark renders, the colour SSD of the estimate, median per
            video): 0.001-0.003 where the clothes are the key
            frame's (at most 0.0094 in any frame), 0.017-0.032 in other clothes (down to
            0.005 in some frames); the default is the temperature, where the likelihood
            has fallen to 1/e of a perfect fit.
        prune_tolerance: a head/torso key-frame point near a quadrangle side may only match
            frame points within this distance of the matched quadrangle's side.
        particles: particles per joint of the chain filter.
        draws: backward-simulation draws averaged for the estimate.
        sigma: link length sd, x the key-frame link length (default for every link).
        delta: link angle sd, radians (default for every link).
        link_sigma, link_delta: per-joint values (joint name -> value) overriding them;
            what ``kfstudio learn`` fits.
        gamma: sd of the transferred estimate about the true joint.
        rho: share of transferred estimates that are outliers (uniform over the region).
        rho1: share of a joint's particles propagated through the chain prior.
        search_share: share drawn where the key frame's intensity profile of the link fits
            the frame best.
        colour_lambda: p(z | P) = exp(-lambda z), z the mean squared RGB difference of the
            L x L patches in [0, 1] units.
    """

    seed: int = 0
    body_particles: int = 100
    body_walk: tuple[float, float, float] = (0.03, 0.02, 0.04)
    body_reinit: float = 0.3
    body_temperature: float = 0.01
    body_fit: float = 0.01
    prune_tolerance: float = 0.08
    particles: int = 150
    draws: int = 100
    sigma: float = 0.2
    delta: float = 0.45
    link_sigma: dict[str, float] = field(default_factory=dict)
    link_delta: dict[str, float] = field(default_factory=dict)
    gamma: float = 0.04
    rho: float = 0.2
    rho1: float = 0.3
    search_share: float = 0.2
    colour_lambda: float = 20.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in INT_FIELDS:
                hi = SEED_MAX if f.name == "seed" else INT_MAX
                if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= hi:
                    raise ValueError(f"{f.name} must be an integer in 0..{hi}, got {v!r}")
            elif f.name == "body_walk":
                if not isinstance(v, tuple) or len(v) != 3 or not all(map(_real, v)):
                    raise ValueError(f"body_walk must be 3 numbers >= 0, got {v!r}")
            elif f.name in ("link_sigma", "link_delta"):
                if not isinstance(v, dict) or not all(
                        isinstance(k, str) and _real(x) for k, x in v.items()):
                    raise ValueError(f"{f.name} must map joint names to numbers >= 0, "
                                     f"got {v!r}")
            elif not _real(v):
                raise ValueError(f"{f.name} must be a finite number >= 0, got {v!r}")
        for name in ("rho", "rho1", "search_share", "body_reinit"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)}")
        if self.rho1 + self.search_share >= 1:
            raise ValueError("rho1 + search_share must leave a share for the normals at the "
                             f"observations, got {self.rho1} + {self.search_share}")
        if self.particles < 2 or self.draws < 1 or self.body_particles < 2:
            raise ValueError("particles, draws and body_particles must be positive")

    def sigma_of(self, joint: str) -> float:
        return float(self.link_sigma.get(joint, self.sigma))

    def delta_of(self, joint: str) -> float:
        return float(self.link_delta.get(joint, self.delta))

    def to_dict(self) -> dict:
        out = asdict(self)
        out["body_walk"] = list(self.body_walk)
        return out

    @staticmethod
    def from_dict(data: dict) -> LocaliseConfig:
        if not isinstance(data, dict):
            raise ValueError(f"the parameters must be a JSON object, got {type(data).__name__}")
        known = {f.name for f in fields(LocaliseConfig)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown localisation parameters {unknown}; known: {sorted(known)}")
        data = dict(data)
        if isinstance(data.get("body_walk"), list):
            data["body_walk"] = tuple(data["body_walk"])
        return replace(LocaliseConfig(), **data)
