"""Errors raised for bad input (they always name the file, the line and the field), and the line and number
readers of the text formats that raise them."""

from __future__ import annotations

import math
from collections.abc import Iterator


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


def token_rows(path, counts: tuple[int, ...], expected: str, sep: str | None = None) -> Iterator[tuple[int, list[str]]]:
    """``(line number, tokens)`` for every line of the text file ``path`` that is neither blank nor a ``#`` comment.

    Tokens are split on whitespace, or on ``sep`` and stripped. A line whose number of tokens is not
    in ``counts`` raises a :class:`DataFormatError` ``expected <expected>, got N columns``.
    """
    with open(path) as fh:
        for lineno, line in enumerate(fh, 1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            tok = text.split() if sep is None else [t.strip() for t in text.split(sep)]
            if len(tok) not in counts:
                raise DataFormatError(path, lineno, None, f"expected {expected}, got {len(tok)} columns")
            yield lineno, tok
