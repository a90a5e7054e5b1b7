import os
from pathlib import Path

import numpy as np
import pytest

from kfstudio.model import EdgeSet

REPO = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path | None:
    env = os.environ.get("KFSTUDIO_SHARED_DATA")
    path = Path(env) if env else REPO.parent / "shared" / "data"
    return path if path.is_dir() else None


@pytest.fixture
def shared_data() -> Path:
    path = shared_data_dir()
    if path is None:
        pytest.skip("../shared/data is absent (set KFSTUDIO_SHARED_DATA to use real data)")
    return path


def random_edges(rng: np.random.Generator, n: int, *, grid: bool = False) -> EdgeSet:
    """Random points and tangents; ``grid`` makes many zero signs (integer grid, 45-degree
    tangents: collinear triples, parallel and vertical tangents, coincident points)."""
    if grid:
        pts = rng.integers(0, 5, (n, 2)).astype(np.float64)
        ang = rng.integers(0, 4, n) * np.pi / 4
    else:
        pts = rng.uniform(0, 100, (n, 2))
        ang = rng.uniform(0, np.pi, n)
    return EdgeSet(pts, ang)
