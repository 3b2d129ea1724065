"""OpenSim ``.mot`` / ``.sto`` storage files (version 1 ``key=value`` headers and the older style).

``read_storage`` returns the values exactly as written (angles stay in degrees when the header
says ``inDegrees=yes``) together with the header; convert with
:func:`jaxmbd.datasets.opensim_coordinates_to_engine`.
"""

from __future__ import annotations

import re
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from jaxmbd.files import open_atomic

from ._records import Storage
from ._text import MAX_MAGNITUDE, check_rows, number, read_lines, readonly, refuse_nan, unique_names
from .errors import DataFormatError, DataWarning

_KNOWN_KEYS = {"version", "nrows", "ncolumns", "indegrees", "datarows", "datacolumns", "range", "name", "datatype"}
_ROWS_KEYS = ("nrows", "datarows")
_COLS_KEYS = ("ncolumns", "datacolumns")
_TRANSLATION = re.compile(r"(^|_)t[xyz]$")


@dataclass
class _Parsed:
    storage: Storage
    label_line: int
    key_lines: dict[str, int]


def column_units(columns, in_degrees: bool | None) -> tuple[str, ...]:
    """Units inferred from OpenSim column names: forces N, points m, torques and moments N m,
    translations m, other coordinates deg/rad from ``inDegrees`` ('' when it is unknown)."""
    out = []
    for c in columns:
        if re.search(r"ground_force_v[xyz]$|_force$|_force_[xyz]$", c):
            out.append("N")
        elif re.search(r"ground_force_p[xyz]$", c):
            out.append("m")
        elif re.search(r"ground_torque_[xyz]$|_moment$|_torque$", c):
            out.append("N m")
        elif _TRANSLATION.search(c):
            out.append("m")
        elif in_degrees is None:
            out.append("")
        else:
            out.append("deg" if in_degrees else "rad")
    return tuple(out)


def _header(source: str, lines: list[str]):
    end = next((i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader"), None)
    if end is None:
        raise DataFormatError(source, max(len(lines), 1), "endheader", "no 'endheader' line")
    header: dict[str, str] = {}
    key_lines: dict[str, int] = {}
    comments: list[str] = []
    title = ""
    for i in range(end):
        raw = lines[i].strip()
        kv = None
        if "=" in raw:
            k, v = raw.split("=", 1)
            kv = (k.strip(), v.strip())
        elif raw.split(maxsplit=1) and raw.split(maxsplit=1)[0].lower() in _KNOWN_KEYS:
            parts = raw.split(maxsplit=1)
            kv = (parts[0], parts[1].strip() if len(parts) > 1 else "")
        if i == 0 and (kv is None or kv[0].lower() not in _KNOWN_KEYS):
            title = raw
            continue
        if kv is None or not kv[0]:
            if raw:
                comments.append(raw)
            continue
        if kv[0].lower() == "name" and not title:
            title = kv[1]
        if kv[0] in header:
            raise DataFormatError(source, i + 1, kv[0], f"header key {kv[0]!r} given twice")
        header[kv[0]] = kv[1]
        key_lines[kv[0].lower()] = i + 1
    return end, header, key_lines, comments, title


def _declared(source, header, key_lines, keys) -> tuple[int, str] | None:
    for k, v in header.items():
        if k.lower() in keys:
            try:
                n = int(v.strip())
            except ValueError:
                raise DataFormatError(source, key_lines[k.lower()], k, f"{v[:40]!r} is not an integer") from None
            if n < 0:
                raise DataFormatError(source, key_lines[k.lower()], k, f"negative count {n}")
            return n, k
    return None


def _in_degrees(source, header, key_lines) -> bool | None:
    for k, v in header.items():
        if k.lower() == "indegrees":
            s = v.strip().lower()
            if s in ("yes", "true", "1"):
                return True
            if s in ("no", "false", "0"):
                return False
            raise DataFormatError(source, key_lines["indegrees"], k, f"{v[:40]!r} is not yes or no")
    return None


def _drop_repeated_times(source, table, row_lines, time_field):
    """Rows that repeat the previous row's time exactly are dropped, as OpenSim's Storage does
    (a warning names the first); other non-increasing times stay errors (`check_rows`)."""
    if table.shape[0] < 2:
        return table, row_lines
    repeat = np.concatenate([[False], table[1:, 0] == table[:-1, 0]])
    if not repeat.any():
        return table, row_lines
    first = int(np.flatnonzero(repeat)[0])
    same = np.array_equal(table[first], table[first - 1], equal_nan=True)
    warnings.warn(DataWarning(
        source, row_lines[first], time_field,
        f"time {table[first, 0]!r} repeats on {int(repeat.sum())} row(s); the repeated rows are dropped"
        + ("" if same else " (their values differ from the first row of that time)"),
    ), stacklevel=4)  # fmt: skip
    keep = ~repeat
    return table[keep], [ln for ln, k in zip(row_lines, keep) if k]


def _plain_numbers(rows: list[list[str]]):
    """The cells as a float table when every one is a plain finite number within `MAX_MAGNITUDE`
    (what `number` reads as `float` does), else None: the fast path of the data rows."""
    flat = [c for cells in rows for c in cells]
    text = "".join(flat)
    if not text.isascii() or "_" in text:
        return None
    try:
        values = np.array([float(c) for c in flat], dtype=np.float64)
    except ValueError:
        return None
    if not np.all(np.abs(values) <= MAX_MAGNITUDE):  # NaN, inf and out-of-range cells fail this too
        return None
    return values.reshape(len(rows), -1) if rows else values.reshape(0, 0)


def parse_storage(path) -> _Parsed:
    """Parse a storage file; also returns the line of the column labels (for callers' errors)."""
    source, lines = read_lines(path)
    end, header, key_lines, comments, title = _header(source, lines)
    in_degrees = _in_degrees(source, header, key_lines)
    i = end + 1
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise DataFormatError(source, len(lines), "time", "no column labels after 'endheader'")
    label_line = i + 1
    raw = lines[i]
    labels = [c.strip() for c in raw.split("\t")] if "\t" in raw else raw.split()
    while labels and not labels[-1]:
        labels.pop()
    if not labels:
        raise DataFormatError(source, label_line, "time", "empty column-label line")
    unique_names(source, label_line, labels)
    if labels[0].lower() != "time":
        raise DataFormatError(source, label_line, labels[0], "the first column must be 'time'")
    ncol = _declared(source, header, key_lines, _COLS_KEYS)
    if ncol is not None and ncol[0] != len(labels):  # OpenSim warns and reads the labels
        warnings.warn(DataWarning(
            source, key_lines[ncol[1].lower()], ncol[1],
            f"header says {ncol[0]} columns but line {label_line} has {len(labels)} labels; the labels are used",
        ), stacklevel=3)  # fmt: skip
    cells_of: list[list[str]] = []
    row_lines: list[int] = []
    width = len(labels)
    for j in range(i + 1, len(lines)):
        cells = lines[j].split()
        if not cells:
            continue
        if len(cells) != width:
            field = labels[len(cells)] if len(cells) < width else None
            raise DataFormatError(source, j + 1, field, f"expected {width} values, found {len(cells)}")
        cells_of.append(cells)
        row_lines.append(j + 1)
    rows = _plain_numbers(cells_of)
    if rows is None:  # something `number` refuses or reads specially: cell by cell, naming the cell
        rows = [[number(c, source, line, labels[k]) for k, c in enumerate(cells)] for line, cells in zip(row_lines, cells_of)]
    nrow = _declared(source, header, key_lines, _ROWS_KEYS)
    if nrow is not None and nrow[0] != len(rows):
        warnings.warn(DataWarning(
            source, key_lines[nrow[1].lower()], nrow[1],
            f"header says {nrow[0]} rows but the file has {len(rows)} data rows; all {len(rows)} are read",
        ), stacklevel=3)  # fmt: skip
    table = np.array(rows, dtype=np.float64).reshape(len(rows), width)
    table, row_lines = _drop_repeated_times(source, table, row_lines, labels[0])
    check_rows(source, table[:, 0], table[:, 1:], row_lines or [label_line], labels[0])
    refuse_nan(source, table, row_lines, labels)
    columns = tuple(labels[1:])
    storage = Storage(
        time=readonly(table[:, 0]),
        columns=columns,
        data=readonly(table[:, 1:]),
        units=column_units(columns, in_degrees),
        source=source,
        header=MappingProxyType(header),
        title=title,
        in_degrees=in_degrees,
        comments=tuple(comments),
        row_lines=tuple(row_lines),
    )
    return _Parsed(storage, label_line, key_lines)


def read_storage(path: str | os.PathLike[str]) -> Storage:
    """Read an OpenSim ``.mot``/``.sto`` file: raw values as in the file, plus its header.

    Returns a :class:`Storage` with ``time`` (n,) s, ``data`` (n, ncol) in the file's units
    (degrees when ``in_degrees``), ``columns`` (time excluded), inferred ``units``, ``header``
    (``version``, ``nRows``, ``nColumns``, ``inDegrees``, ...), ``title`` and ``comments``.
    Raises :class:`DataFormatError` naming file, line and field for any malformed content,
    a NaN or infinite cell, or a value beyond +-1e6 (docs/datasets.md, "NaN policy").
    """
    return parse_storage(path).storage


def write_storage(path: str | os.PathLike[str], time: npt.ArrayLike, columns: Sequence[str], data: npt.ArrayLike, *, title: str = "jaxmbd", in_degrees: bool = False) -> None:
    """Write an OpenSim storage (version 1 header, tab-separated, ``time`` first) that OpenSim
    and `read_storage` read back: ``time`` (n,) s, ``columns`` names (time excluded), ``data``
    (n, len(columns)); values with 10 significant digits."""
    time = np.asarray(time, dtype=float)
    table = np.column_stack([time, np.asarray(data, dtype=float).reshape(len(time), -1)])
    with open_atomic(path) as fh:
        fh.write(f"{title}\nversion=1\nnRows={table.shape[0]}\nnColumns={table.shape[1]}\n")
        fh.write(f"inDegrees={'yes' if in_degrees else 'no'}\nendheader\n")
        fh.write("\t".join(("time", *columns)) + "\n")
        for row in table:
            fh.write("\t".join(f"{v:.10g}" for v in row) + "\n")
