"""The header every kfstudio file format starts with: "format" and "format_version"."""

from __future__ import annotations


def check_header(doc, fmt: str, version: int, where: str, error: type[Exception]) -> int:
    """The ``format_version`` of the JSON header ``doc`` after checking that it is ``fmt``
    and no newer than ``version`` (what this kfstudio reads); otherwise ``error`` with a
    message that starts with ``where`` (the file)."""
    if not isinstance(doc, dict) or doc.get("format") != fmt:
        raise error(f'{where}: "format" must be "{fmt}" (not a {fmt} file)')
    got = doc.get("format_version")
    if not isinstance(got, int) or isinstance(got, bool):
        raise error(f'{where}: "format_version" must be an integer, got {got!r}')
    if got > version:
        raise error(f"{where}: made by a newer kfstudio (format_version {got}; this one reads "
                    f"up to {version}); upgrade kfstudio to open it")
    return got
