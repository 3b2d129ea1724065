"""C3D motion-capture files through the optional ``ezc3d`` package (``pip install 'jaxmbd[c3d]'``)."""

from __future__ import annotations

import os
import struct
from types import MappingProxyType

import numpy as np

from ._plausible import check_marker_scale
from ._records import AnalogData, MarkerTrajectory
from ._text import MAX_MAGNITUDE, readonly, unique_names
from .errors import DataFormatError
from .trc import length_scale


def _ezc3d():
    try:
        import ezc3d
    except ImportError as e:
        raise ImportError("reading C3D files needs ezc3d: pip install 'jaxmbd[c3d]'") from e
    return ezc3d


def _param(params, group: str, name: str, default=None):
    try:
        return params[group][name]["value"]
    except (KeyError, TypeError):
        return default


def _check_size(source: str) -> None:
    """Refuse a file shorter than its header's frames need (a truncated C3D), or without a header."""
    size = os.path.getsize(source)
    with open(source, "rb") as fh:
        head = fh.read(512)
        if len(head) < 512 or head[1] != 0x50 or head[0] < 2:
            raise DataFormatError(source, None, "c3d header", f"not a C3D file ({size} bytes; a C3D header is a 512-byte block with 0x50 in byte 2)")
        fh.seek((head[0] - 1) * 512)
        param = fh.read(4)
    if len(param) < 4 or param[3] not in (84, 85, 86):
        raise DataFormatError(source, None, "c3d parameters", f"truncated or corrupt: no parameter section at block {head[0]}")
    order = ">" if param[3] == 86 else "<"
    points, analogs, first, last = struct.unpack(order + "4H", head[2:10])
    floats = head[{84: 15, 85: 13, 86: 12}[param[3]]] & 0x80  # sign bit of the scale factor
    start = struct.unpack(order + "H", head[16:18])[0]
    frames = last - first + 1
    if frames <= 0 or last >= 65535:  # long files keep the frame count in the parameters
        return
    need = (start - 1) * 512 + frames * (4 * points + analogs) * (4 if floats else 2)
    if size < need:
        raise DataFormatError(source, None, "c3d data", f"truncated: {size} bytes, but the header's {frames} frames of {points} "
                              f"points and {analogs} analog values need {need}")  # fmt: skip


def _check_points(source: str, labels, xyz) -> None:
    """Refuse infinite points and values beyond `MAX_MAGNITUDE` (NaN: ezc3d's missing marker)."""
    finite = np.where(np.isnan(xyz), 0.0, xyz)
    mask = (~np.isfinite(finite) | (np.abs(finite) > MAX_MAGNITUDE)).any(axis=-1)
    if mask.any():
        i, k = np.argwhere(mask)[0]
        raise DataFormatError(source, None, f"POINT {labels[k]}", f"frame {i + 1}: the position is infinite or beyond "
                              f"+-{MAX_MAGNITUDE:g} in the file's unit ({int(mask.sum())} in all)")  # fmt: skip


def read_c3d(path: str | os.PathLike[str]) -> MarkerTrajectory:
    """Read a C3D file: markers as a :class:`MarkerTrajectory` (m, laboratory axes as stored)
    with ``analog`` channels (:class:`AnalogData`, their own rate and units) when present.

    ``time`` starts at the header's first frame / rate. Invalid points (negative residual) are
    NaN. Point units from ``POINT:UNITS`` (mm, cm or m; anything else is a DataFormatError).
    **Raises:** `DataFormatError` for a truncated file (shorter than its header's frames), an
    infinite point or one beyond +-1e6, markers whose scale does not fit the unit.
    """
    ezc3d = _ezc3d()
    source = os.fspath(path)
    if not os.path.isfile(source):
        raise FileNotFoundError(source)
    _check_size(source)
    try:
        c = ezc3d.c3d(source)
    except Exception as e:  # ezc3d raises plain RuntimeError/ValueError on corrupt files
        raise DataFormatError(source, None, "c3d", f"ezc3d could not read the file: {e}") from None
    params = c["parameters"]
    hdr = c["header"]["points"]
    rate = float(hdr["frame_rate"])
    first = int(hdr["first_frame"])
    pts = np.asarray(c["data"]["points"], dtype=np.float64)  # (4, m, n)
    labels = [str(x).strip() for x in (_param(params, "POINT", "LABELS", []) or [])][: pts.shape[1]]
    if len(labels) != pts.shape[1]:
        raise DataFormatError(source, None, "POINT:LABELS", f"{len(labels)} labels for {pts.shape[1]} points")
    unique_names(source, None, labels, "marker")
    units = (_param(params, "POINT", "UNITS", ["mm"]) or ["mm"])[0]
    scale = length_scale(str(units), source, None, "POINT:UNITS")
    raw = np.moveaxis(pts[:3], (0, 1, 2), (2, 1, 0))  # (n, m, 3) in the file's unit
    invalid = np.zeros(raw.shape[:2], dtype=bool)
    residuals = c["data"].get("meta_points", {}).get("residuals") if isinstance(c["data"], dict) else None
    if residuals is not None:
        res = np.asarray(residuals, dtype=np.float64)  # (1, m, n)
        if res.shape == (1, pts.shape[1], pts.shape[2]):
            invalid = (res[0] < 0).T
    _check_points(source, labels, raw)
    xyz = np.where(invalid[..., None], np.nan, raw * scale)
    check_marker_scale(source, xyz, str(units), None, "POINT:UNITS")
    n = xyz.shape[0]
    if not rate > 0 and n:
        raise DataFormatError(source, None, "frame_rate", f"point rate must be positive, got {rate}")
    time = (first + np.arange(n)) / rate if n else np.zeros(0)
    analog = None
    an = np.asarray(c["data"]["analogs"], dtype=np.float64)  # (1, channels, samples)
    if an.ndim == 3 and an.shape[1] > 0 and an.shape[2] > 0:
        arate = float(c["header"]["analogs"]["frame_rate"])
        alabels = [str(x).strip() for x in (_param(params, "ANALOG", "LABELS", []) or [])][: an.shape[1]]
        alabels += [f"analog{k + 1}" for k in range(len(alabels), an.shape[1])]
        aunits = [str(x).strip() for x in (_param(params, "ANALOG", "UNITS", []) or [])][: an.shape[1]]
        aunits += [""] * (an.shape[1] - len(aunits))
        analog = AnalogData(
            time=readonly(first / rate + np.arange(an.shape[2]) / arate),
            columns=tuple(alabels),
            data=readonly(an[0].T),
            units=tuple(aunits),
            rate=arate,
            source=source,
        )
    header = {"Units": str(units), "DataRate": repr(rate), "FirstFrame": str(first), "NumFrames": str(n), "NumMarkers": str(len(labels))}
    return MarkerTrajectory(
        time=readonly(time),
        names=tuple(labels),
        positions=readonly(xyz),
        rate=rate,
        source=source,
        header=MappingProxyType(header),
        analog=analog,
    )
