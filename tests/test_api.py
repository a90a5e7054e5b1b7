"""The Python API as a user's plain script calls it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "forehand"

SCRIPT = f"""
from pathlib import Path
import tempfile
from kfstudio.analysis import analyse, track
from kfstudio.evaluation.cases import trimmed
from kfstudio.io.library import read_library

tmp = Path(tempfile.mkdtemp())
video, _ = trimmed(Path({str(SAMPLE)!r}), tmp / "clip", 24)
library = read_library(Path({str(SAMPLE)!r}) / "library.kfl")
analysis = analyse(video, library, workers=2)
result = track(analysis, library, workers=2)
print("tracked", result.joints.shape)
"""


def test_a_script_without_a_main_guard_runs_with_workers(tmp_path):
    """Spawned workers must not re-run the user's script (multiprocessing's bootstrapping
    error); no `if __name__ == "__main__":` is needed."""
    script = tmp_path / "plain.py"
    script.write_text(SCRIPT)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         cwd=tmp_path, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "tracked (24, 14, 4)" in out.stdout and "bootstrapping" not in out.stderr
