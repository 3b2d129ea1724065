"""Shared text-file helpers for the readers: lines with numbers, strict numeric cells."""

from __future__ import annotations

import math
import os

import numpy as np

from .errors import DataFormatError


def read_lines(path) -> tuple[str, list[str]]:
    """The file's lines (1-based line i is ``lines[i - 1]``), without line endings.

    UTF-8, falling back to Latin-1; a file with NUL bytes is refused as binary.
    """
    source = os.fspath(path)
    with open(source, "rb") as fh:
        raw = fh.read()
    if b"\x00" in raw:
        raise DataFormatError(source, raw[: raw.index(b"\x00")].count(b"\n") + 1, None, "binary data (NUL byte)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    if text.startswith("\ufeff"):
        text = text[1:]
    lines = [ln[:-1] if ln.endswith("\r") else ln for ln in text.split("\n")]
    if lines and lines[-1] == "":
        lines.pop()
    return source, lines


_NAN = {"nan", "+nan", "-nan", "-nan(ind)", "1.#qnan", "-1.#ind"}
#: Largest magnitude of a cell (angles in deg or rad, forces N, positions m or mm, times s):
#: beyond it a value is an overflow or a corrupted cell, never a measurement.
MAX_MAGNITUDE = 1e6


def number(cell: str, source: str, line: int, field: str, *, allow_nan: bool = True) -> float:
    """Parse one numeric cell: plain ASCII decimal or NaN (missing); no inf, no underscores."""
    c = cell.strip()
    if allow_nan and c.lower() in _NAN:
        return math.nan
    if not c:
        raise DataFormatError(source, line, field, "empty cell where a number is expected")
    if not c.isascii() or "_" in c:
        raise DataFormatError(source, line, field, f"{c[:40]!r} is not a number")
    try:
        v = float(c)
    except ValueError:
        raise DataFormatError(source, line, field, f"{c[:40]!r} is not a number") from None
    if math.isnan(v):
        if not allow_nan:
            raise DataFormatError(source, line, field, "NaN where a value is required")
        return v
    if math.isinf(v):
        raise DataFormatError(source, line, field, f"{c[:40]!r} is not finite")
    if abs(v) > MAX_MAGNITUDE:
        raise DataFormatError(source, line, field, f"{c[:40]!r} is beyond +-{MAX_MAGNITUDE:g}: no angle, force or position is that large")
    return v


def check_rows(source: str, time: np.ndarray, data: np.ndarray, lines: list[int], time_field: str) -> None:
    """Refuse an empty table, NaN or non-increasing time and all-NaN data rows."""
    if time.size == 0:
        raise DataFormatError(source, (lines[-1] if lines else None), None, "no data rows")
    bad = np.flatnonzero(~np.isfinite(time))
    if bad.size:
        raise DataFormatError(source, lines[bad[0]], time_field, "time is missing (NaN)")
    step = np.diff(time)
    bad = np.flatnonzero(step <= 0)
    if bad.size:
        i = bad[0] + 1
        raise DataFormatError(
            source, lines[i], time_field, f"time not increasing: {time[i]!r} after {time[i - 1]!r}"
        )
    if data.shape[1]:
        empty = np.flatnonzero(np.all(np.isnan(data), axis=1))
        if empty.size:
            raise DataFormatError(source, lines[empty[0]], "(all columns)", "every value of this row is NaN")


def refuse_nan(source: str, table: np.ndarray, lines, labels, allowed=None) -> None:
    """Refuse a NaN cell (the first names its line and column); `allowed` (ncol,) bool marks
    the columns where NaN means a missing value (markers)."""
    bad = np.isnan(table)
    if allowed is not None:
        bad &= ~np.asarray(allowed)[None, :]
    hits = np.argwhere(bad)
    if hits.size:
        i, k = hits[0]
        raise DataFormatError(source, lines[i], labels[k], f"NaN ({int(bad.sum())} cell(s) in all): values must be complete")


def readonly(a) -> np.ndarray:
    """A float64 copy that cannot be written to (records are frozen)."""
    out = np.array(a, dtype=np.float64)
    out.flags.writeable = False
    return out


def unique_names(source: str, line: int | None, names, what: str = "column") -> None:
    """Refuse empty or duplicated column names."""
    seen: set[str] = set()
    for k, n in enumerate(names):
        if not n:
            raise DataFormatError(source, line, f"{what} {k + 1}", f"empty {what} name")
        if n in seen:
            raise DataFormatError(source, line, n, f"duplicate {what} {n!r}")
        seen.add(n)
