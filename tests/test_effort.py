"""The annotation-effort benchmark's quick mode runs end to end (the issue asks that it
finish within 5 minutes for the tests)."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_annotation_effort_quick(tmp_path):
    t = time.monotonic()
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "annotation_effort.py"),
                          "--quick", "--out", str(tmp_path)], capture_output=True, text=True,
                         cwd=tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    seqs = [line for line in lines if line.startswith(("sample", "render"))]
    assert len(seqs) == 2 and all("kfstudio" in s and "anchored LK" in s for s in seqs)
    ratio = re.search(r"clicks ratio kfstudio/interpolation = ([0-9.]+)", out.stdout)
    assert ratio and 0 < float(ratio.group(1)) < 5
    floor = re.search(r"starting key frames allow .* = ([0-9.]+)", out.stdout)
    assert floor and 0 < float(floor.group(1)) <= float(ratio.group(1))
    assert (tmp_path / "annotation_effort.png").stat().st_size > 10_000
    assert time.monotonic() - t < 300
