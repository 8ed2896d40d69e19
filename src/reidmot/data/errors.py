"""Errors raised for bad input: they always name the file, the line and the field."""

from __future__ import annotations

import math


class DataFormatError(ValueError):
    """A malformed input file. ``str(err)`` reads ``path:line: field 'name': what is wrong``."""

    def __init__(self, path, line: int | None, field: str | None, message: str):
        self.path = str(path)
        self.line = line
        self.field = field
        where = self.path if line is None else f"{self.path}:{line}"
        what = f"field '{field}': {message}" if field else message
        super().__init__(f"{where}: {what}")


def parse_number(path, line: int, field: str, token: str, finite: bool = True) -> float:
    """``float(token)``, or a :class:`DataFormatError` naming the file, line and field for a token that
    is not a number (or, with ``finite``, is NaN or infinite)."""
    try:
        value = float(token)
    except ValueError:
        raise DataFormatError(path, line, field, f"expected a number, got {token!r}") from None
    if finite and not math.isfinite(value):
        raise DataFormatError(path, line, field, f"non-finite value {token!r}")
    return value
