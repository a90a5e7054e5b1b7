import os
from pathlib import Path

import numpy as np
import pytest

from kfstudio.model import EdgeSet

REPO = Path(__file__).resolve().parents[1]


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true",
                     help="also run the slow set (tests marked slow; CI runs them)")


def pytest_collection_modifyitems(config, items):
    """The slow set (end-to-end runs of the accuracy report and the sample, a kill -9
    trial; about 7 minutes on 2 cores) runs with --slow or KFSTUDIO_SLOW_TESTS=1, as CI
    does; otherwise each is skipped with that reason."""
    if config.getoption("--slow") or os.environ.get("KFSTUDIO_SLOW_TESTS") == "1":
        return
    skip = pytest.mark.skip(reason="the slow set: run with --slow (CI runs it)")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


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
