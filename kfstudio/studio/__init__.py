"""The browser studio (viser); ``Session`` holds its state and is usable without a browser."""

from .session import Session

__all__ = ["Session"]
