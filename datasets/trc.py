"""``.trc`` marker files (PathFileType 4), converted to metres from the header's ``Units``."""

from __future__ import annotations

import os
from types import MappingProxyType

import numpy as np

from ._plausible import check_marker_scale
from ._records import MarkerTrajectory
from ._text import check_rows, number, read_lines, readonly, unique_names
from .errors import DataFormatError

#: metres per unit for the length units accepted in TRC and C3D headers
LENGTH_UNITS = MappingProxyType({"mm": 1e-3, "cm": 1e-2, "m": 1.0})


def length_scale(unit: str, source: str, line: int | None, field: str) -> float:
    """Metres per ``unit`` (mm, cm or m, case-insensitive); otherwise DataFormatError."""
    try:
        return LENGTH_UNITS[unit.strip().lower()]
    except KeyError:
        raise DataFormatError(source, line, field, f"unknown length unit {unit.strip()[:20]!r} (mm, cm or m)") from None


def _int(cell: str, source: str, line: int, field: str) -> int:
    v = number(cell, source, line, field, allow_nan=False)
    if v != int(v) or v < 0:
        raise DataFormatError(source, line, field, f"{cell.strip()[:20]!r} is not a count")
    return int(v)


def read_trc(path: str | os.PathLike[str]) -> MarkerTrajectory:
    """Read a ``.trc`` marker file.

    Returns a :class:`MarkerTrajectory`: ``time`` (n,) s from the Time column, ``positions``
    (n, m, 3) in metres (scaled from ``Units``: mm, cm or m; other units are an error), empty
    cells as NaN, ``rate`` = DataRate Hz, axes as in the file (OpenSim: X forward, Y up, Z right).
    **Raises:** `DataFormatError` (file, line, field) for malformed content, a value beyond
    +-1e6, or markers whose scale does not fit ``Units`` (`_plausible.check_marker_scale`).
    """
    source, lines = read_lines(path)
    if len(lines) < 5:
        raise DataFormatError(source, max(len(lines), 1), None, "truncated header: a TRC header has 5 lines")
    if not lines[0].startswith("PathFileType"):
        raise DataFormatError(source, 1, "PathFileType", "not a TRC file (line 1 must start with PathFileType)")
    keys = [k.strip() for k in lines[1].split("\t")]
    values = [v.strip() for v in lines[2].split("\t")]
    while keys and not keys[-1]:
        keys.pop()
    if len(values) < len(keys):
        raise DataFormatError(source, 3, keys[len(values)] if keys else None, f"{len(keys)} header keys but {len(values)} values")
    unique_names(source, 2, keys, "header key")
    header = dict(zip(keys, values))
    for required in ("DataRate", "NumFrames", "NumMarkers", "Units"):
        if required not in header:
            raise DataFormatError(source, 2, required, "missing header key")
    rate = number(header["DataRate"], source, 3, "DataRate", allow_nan=False)
    if rate <= 0:
        raise DataFormatError(source, 3, "DataRate", f"rate must be positive, got {rate}")
    nframes = _int(header["NumFrames"], source, 3, "NumFrames")
    nmarkers = _int(header["NumMarkers"], source, 3, "NumMarkers")
    scale = length_scale(header["Units"], source, 3, "Units")

    labels = [c.strip() for c in lines[3].split("\t")]
    if len(labels) < 2 or not labels[0].lower().startswith("frame") or labels[1].lower() != "time":
        raise DataFormatError(source, 4, "Frame#", "line 4 must start with Frame# and Time")
    names = [n for n in labels[2:] if n]
    unique_names(source, 4, names, "marker")
    if len(names) != nmarkers:
        raise DataFormatError(source, 3, "NumMarkers", f"header says {nmarkers} markers but line 4 names {len(names)}")
    width = 2 + 3 * nmarkers
    fields = ["Frame#", "Time"] + [f"{n}_{a}" for n in names for a in "xyz"]

    rows, row_lines = [], []
    for j in range(5, len(lines)):
        cells = lines[j].split("\t")
        if not lines[j].strip():
            continue
        if len(cells) < width:
            raise DataFormatError(source, j + 1, fields[len(cells)], f"expected {width} cells, found {len(cells)}")
        if any(c.strip() for c in cells[width:]):
            raise DataFormatError(source, j + 1, None, f"more than {width} cells")
        _int(cells[0], source, j + 1, "Frame#")
        row = [number(cells[1], source, j + 1, "Time", allow_nan=False)]
        row += [number(c, source, j + 1, fields[k + 2]) if c.strip() else np.nan for k, c in enumerate(cells[2:width])]
        rows.append(row)
        row_lines.append(j + 1)
    if len(rows) != nframes:
        raise DataFormatError(source, 3, "NumFrames", f"header says {nframes} frames but the file has {len(rows)}")
    table = np.array(rows, dtype=np.float64).reshape(len(rows), width - 1)
    check_rows(source, table[:, 0], table[:, 1:], row_lines or [5], "Time")
    header["PathFileType"] = lines[0].split("\t")[1].strip() if "\t" in lines[0] else ""
    positions = table[:, 1:].reshape(len(rows), nmarkers, 3) * scale
    check_marker_scale(source, positions, header["Units"].strip(), 3, "Units")
    return MarkerTrajectory(
        time=readonly(table[:, 0]),
        names=tuple(names),
        positions=readonly(positions),
        rate=float(rate),
        source=source,
        header=MappingProxyType(header),
    )
