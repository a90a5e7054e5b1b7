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


@pytest.fixture(autouse=True, scope="session")
def _user_folders(tmp_path_factory):
    """Caches, projects and crash logs of everything the tests run go to a temporary
    folder, never into the user's home or the checkout."""
    root = tmp_path_factory.mktemp("user")
    old = {k: os.environ.get(k) for k in ("KFSTUDIO_CACHE", "KFSTUDIO_DATA", "XDG_CACHE_HOME")}
    os.environ["KFSTUDIO_CACHE"] = str(root / "cache")
    os.environ["KFSTUDIO_DATA"] = str(root / "data")
    os.environ["XDG_CACHE_HOME"] = str(root / "xdg-cache")
    yield root
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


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
