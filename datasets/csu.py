"""Cleveland State University planar gait files (``rawdata.txt`` of GaitAnalysisToolKit).

Tab-separated; one header line starting with ``%`` naming ``TimeStamp``, marker columns
``<M>.PosX``/``<M>.PosY`` (m) and force plate columns ``<FP>.ForX``, ``<FP>.ForY`` (N),
``<FP>.MomZ`` (N m about the global origin). X forward, Y up: already the engine's convention.
"""

from __future__ import annotations

import re
import os
from types import MappingProxyType

import numpy as np

from ._plausible import check_marker_scale
from ._records import PlanarGaitTrial
from ._text import check_rows, number, read_lines, readonly, refuse_nan, unique_names
from .errors import DataFormatError
from .processing import mask_cop


#: The lab's column order (GaitAnalysisToolKit's rawdata.txt), used for files without a header.
STANDARD_COLUMNS = (
    "TimeStamp", "RSHO.PosX", "RSHO.PosY", "RGTRO.PosX", "RGTRO.PosY", "RLEK.PosX", "RLEK.PosY", "RLM.PosX", "RLM.PosY",
    "RHEE.PosX", "RHEE.PosY", "RMT5.PosX", "RMT5.PosY", "FP2.ForX", "FP2.ForY", "FP2.MomZ",
)  # fmt: skip


def _unit(name: str) -> str:
    if re.search(r"\.Pos[XYZ]$", name):
        return "m"
    if re.search(r"\.For[XYZ]$", name):
        return "N"
    if re.search(r"\.Mom[XYZ]$", name):
        return "N m"
    return ""


def read_csu(path: str | os.PathLike[str], *, plate: str | None = None, cop_threshold: float = 20.0) -> PlanarGaitTrial:
    """Read a CSU planar ``rawdata.txt``.

    Returns a :class:`PlanarGaitTrial`: ``markers`` (n, m, 2) m with NaN where missing (NaN in
    the file, or both coordinates exactly 0, the lab's mark for a lost marker), ``force`` (n, 2)
    N [ForX, ForY], ``moment`` (n,) N m, ``cop`` (n,) m = MomZ / ForY (NaN where |ForY| <
    ``cop_threshold`` N). ``plate`` picks the force plate prefix when several exist. A file
    without its ``%`` header line is read in the lab's column order (`STANDARD_COLUMNS`), as the
    lab's own code reads it, when it has exactly that many columns.
    **Raises:** `DataFormatError` (file, line, column) for malformed content, NaN outside the
    marker columns, a value beyond +-1e6, or markers whose scale is not metres.
    """
    source, lines = read_lines(path)
    head = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if head is None:
        raise DataFormatError(source, 1, None, "empty file")
    if not lines[head].lstrip().startswith("%"):
        width = len(lines[head].split())
        if width != len(STANDARD_COLUMNS):
            raise DataFormatError(source, head + 1, "TimeStamp", f"no header line starting with '%', and {width} columns "
                                  f"where the lab's layout without a header has {len(STANDARD_COLUMNS)}")  # fmt: skip
        lines = lines[:head] + ["% " + "\t".join(STANDARD_COLUMNS)] + lines[head:]
    labels = [c.strip() for c in lines[head].lstrip()[1:].split("\t")]
    while labels and not labels[-1]:
        labels.pop()
    if not labels:
        raise DataFormatError(source, head + 1, "TimeStamp", "empty header line")
    unique_names(source, head + 1, labels)
    if labels[0] != "TimeStamp":
        raise DataFormatError(source, head + 1, labels[0], "the first column must be 'TimeStamp'")
    columns = labels[1:]

    markers = [c[: -len(".PosX")] for c in columns if c.endswith(".PosX")]
    for m in markers:
        if f"{m}.PosY" not in columns:
            raise DataFormatError(source, head + 1, f"{m}.PosY", "missing column")
    for c in columns:
        if c.endswith(".PosY") and c[: -len(".PosY")] not in markers:
            raise DataFormatError(source, head + 1, c[: -len(".PosY")] + ".PosX", f"missing column (the file has {c})")
    plates = sorted({c.rsplit(".", 1)[0] for c in columns if re.search(r"\.(For[XY]|MomZ)$", c)})
    if plate is None:
        if len(plates) > 1:
            raise DataFormatError(source, head + 1, None, f"several force plates {plates}; pass plate=")
        plate = plates[0] if plates else "FP2"
    for c in (f"{plate}.ForX", f"{plate}.ForY", f"{plate}.MomZ"):
        if c not in columns:
            raise DataFormatError(source, head + 1, c, "missing column")

    width = len(labels)
    rows, row_lines = [], []
    for j in range(head + 1, len(lines)):
        if not lines[j].strip():
            continue
        cells = lines[j].split("\t")
        while len(cells) > width and not cells[-1].strip():
            cells.pop()
        if len(cells) != width:
            field = labels[len(cells)] if len(cells) < width else None
            raise DataFormatError(source, j + 1, field, f"expected {width} values, found {len(cells)}")
        rows.append([number(c, source, j + 1, labels[k]) for k, c in enumerate(cells)])
        row_lines.append(j + 1)
    table = np.array(rows, dtype=np.float64).reshape(len(rows), width)
    check_rows(source, table[:, 0], table[:, 1:], row_lines or [head + 1], "TimeStamp")
    refuse_nan(source, table, row_lines, labels, [_unit(c) == "m" for c in labels])
    data = table[:, 1:]
    col = {c: k for k, c in enumerate(columns)}
    xy = np.stack([np.stack([data[:, col[f"{m}.PosX"]], data[:, col[f"{m}.PosY"]]], axis=-1) for m in markers], axis=1) if markers else np.zeros((len(rows), 0, 2))
    xy = np.where((xy == 0.0).all(axis=-1, keepdims=True), np.nan, xy)  # (0, 0): the lab's missing marker
    check_marker_scale(source, xy, "m", head + 1, f"{markers[0]}.PosX" if markers else None)
    fx, fy, mz = (data[:, col[f"{plate}.{k}"]] for k in ("ForX", "ForY", "MomZ"))
    with np.errstate(divide="ignore", invalid="ignore"):
        cop = mask_cop(mz / fy, fy, cop_threshold)
    missing = np.isnan(xy)
    header = {"comment": lines[head].strip(), "missing_values": str(int(missing.sum()))}
    if missing.any():
        t = table[missing.any(axis=(1, 2)), 0]
        header["missing_span"] = f"{t.min():.3f}-{t.max():.3f} s"
    return PlanarGaitTrial(
        time=readonly(table[:, 0]),
        columns=tuple(columns),
        data=readonly(data),
        units=tuple(_unit(c) for c in columns),
        source=source,
        header=MappingProxyType(header),
        marker_names=tuple(markers),
        markers=readonly(xy),
        force=readonly(np.stack([fx, fy], axis=-1)),
        moment=readonly(mz),
        cop=readonly(cop),
        cop_threshold=float(cop_threshold),
        plate=plate,
    )
