"""What the Files tab downloads: the library, the track in every format, the video with the
skeleton drawn."""

from __future__ import annotations

import tempfile
from pathlib import Path

from ..io.export import export_track
from ..io.library import write_library
from ..model import PROVENANCE


class Downloads:
    """Methods of the Studio (``studio.app``) for what the files tab downloads."""

    # -- export --------------------------------------------------------------------------------
    def library_bytes(self) -> bytes:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "library.kfl"
            write_library(path, self.library)
            return path.read_bytes()

    def track_with_corrections(self):
        if self.result is None:
            raise ValueError("run the matcher first: there is no track to export")
        t = self.corrected_now()  # the frames near each correction fused with it
        joints, prov = t.joints.copy(), t.provenance.copy()
        for f, c in self.session.corrections().items():
            for j, v in c.items():
                joints[f, j, :3], joints[f, j, 3] = v, 1.0
                prov[f, j] = PROVENANCE.index("user")
        from dataclasses import replace

        return replace(t, joints=joints, provenance=prov)

    def track_bytes(self, fmt: str) -> bytes:
        w, h = self.reader.size
        suffix = {"coco": ".json", "cvat": ".xml", "csv": ".csv", "dlc": ".csv", "slp": ".slp",
                  "nwb": ".nwb", "labelstudio": ".json"}[fmt]
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / f"track{suffix}"
            export_track(self.track_with_corrections(), fmt, path, w, h)
            return path.read_bytes()

    def overlay_bytes(self) -> bytes:
        """The video with the track (corrections included) drawn on it, as mp4 bytes."""
        from ..render import render_track

        track = self.track_with_corrections()
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "overlay.mp4"
            render_track(self.session.video, track, path)
            return path.read_bytes()

