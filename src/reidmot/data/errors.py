"""Errors raised for bad input: they always name the file, the line and the field."""

from __future__ import annotations


class DataFormatError(ValueError):
    """A malformed input file. ``str(err)`` reads ``path:line: field 'name': what is wrong``."""

    def __init__(self, path, line: int | None, field: str | None, message: str):
        self.path = str(path)
        self.line = line
        self.field = field
        where = self.path if line is None else f"{self.path}:{line}"
        what = f"field '{field}': {message}" if field else message
        super().__init__(f"{where}: {what}")
