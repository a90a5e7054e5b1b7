"""kfstudio: recognise and track human action in video from a handful of key frames."""

from .model import EdgeSet

__version__ = "0.1.0"

__all__ = ["EdgeSet", "__version__"]
