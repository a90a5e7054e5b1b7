"""The only place that knows paths and formats: video, truth, library, track exports."""

from .atomic import atomic_path, write_bytes_atomic, write_text_atomic
from .truth import Truth, TruthFormatError, read_masks, read_truth, write_masks, write_truth
from .video import VideoError, VideoReader, open_video, write_video

__all__ = [
    "Truth",
    "TruthFormatError",
    "VideoError",
    "VideoReader",
    "atomic_path",
    "open_video",
    "read_masks",
    "read_truth",
    "write_bytes_atomic",
    "write_masks",
    "write_text_atomic",
    "write_truth",
    "write_video",
]
