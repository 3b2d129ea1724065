"""Errors raised by the data readers and the registry."""

from __future__ import annotations

import os


class _Located(Exception):
    """A message about a place in a data file: ``path`` (str), ``line`` (1-based int, or None
    where no line applies), ``field`` (column, header key or element, or None), ``reason``."""

    def __init__(self, path: str | os.PathLike[str] | None, line: int | None, field: str | None, reason: str):
        self.path = os.fspath(path) if path is not None else "<unknown>"
        self.line = line
        self.field = field
        self.reason = reason
        where = self.path
        if line is not None:
            where += f", line {line}"
        if field is not None:
            where += f", field {field!r}"
        super().__init__(f"{where}: {reason}")

    def __reduce__(self):
        return (type(self), (self.path, self.line, self.field, self.reason))


class DataFormatError(_Located, ValueError):
    """A data file that does not parse: the message names the file, the line and the field.

    Attributes: ``path`` (str), ``line`` (1-based int, or None where no line applies),
    ``field`` (column, header key or XML element path, or None) and ``reason`` (str).
    """


class ChecksumError(ValueError):
    """A fetched or mirrored file whose sha256 differs from the registry's: names the file."""

    def __init__(self, path: str | os.PathLike[str], expected: str, actual: str, url: str | None = None):
        self.path = os.fspath(path)
        self.expected = expected
        self.actual = actual
        self.url = url
        src = f" (from {url})" if url else ""
        super().__init__(f"{self.path}{src}: sha256 {actual} does not match the registry's {expected}")

    def __reduce__(self):
        return (type(self), (self.path, self.expected, self.actual, self.url))


class DataWarning(_Located, UserWarning):
    """A file that reads, but not as its header says (counts, ranges, units): names the file,
    the line and the key. Issued with `warnings.warn`; the command line lists them in its report."""
