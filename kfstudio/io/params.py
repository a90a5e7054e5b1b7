"""Localisation parameters as JSON (format "kfstudio-params", version 1), e.g. learnt ones."""

from __future__ import annotations

import json
from pathlib import Path

from ..track.config import LocaliseConfig
from . import safe
from .atomic import write_text_atomic
from .header import check_header

FORMAT, VERSION = "kfstudio-params", 1


class ParamsFormatError(ValueError):
    """A parameter file that is not one, or is broken; the message says what is wrong."""


def write_params(path, config: LocaliseConfig, learnt: dict | None = None) -> None:
    """Write ``config`` (and what it was learnt from, for the record) atomically."""
    doc = {"format": FORMAT, "format_version": VERSION, "params": config.to_dict(),
           "learnt": learnt or {}}
    write_text_atomic(path, json.dumps(doc, indent=1))


def read_params(path) -> LocaliseConfig:
    if not Path(path).exists():
        raise ParamsFormatError(f"{path}: no such parameter file")
    doc = safe.read_json_file(path, ParamsFormatError, limit=safe.MiB)
    check_header(doc, FORMAT, VERSION, str(path), ParamsFormatError)
    try:
        return LocaliseConfig.from_dict(doc.get("params", {}))
    except (TypeError, ValueError) as exc:
        raise ParamsFormatError(f"{path}: {exc}") from None
