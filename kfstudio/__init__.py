"""kfstudio: recognise and track human action in video from a handful of key frames."""

import os

# FFmpeg (inside OpenCV) prints its own errors ("moov atom not found") on stderr before
# kfstudio's one line says what is wrong with the file; set before cv2 is first imported,
# and only where the user has not set it (OPENCV_FFMPEG_LOGLEVEL=24 brings them back)
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

from .model import EdgeSet

__version__ = "0.1.0"

__all__ = ["EdgeSet", "__version__"]
