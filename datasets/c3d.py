"""C3D motion-capture files through the optional ``ezc3d`` package (``pip install 'jaxmbd[c3d]'``)."""

from __future__ import annotations

import os
from types import MappingProxyType

import numpy as np

from ._records import AnalogData, MarkerTrajectory
from ._text import readonly, unique_names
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


def read_c3d(path) -> MarkerTrajectory:
    """Read a C3D file: markers as a :class:`MarkerTrajectory` (m, laboratory axes as stored)
    with ``analog`` channels (:class:`AnalogData`, their own rate and units) when present.

    ``time`` starts at the header's first frame / rate. Invalid points (negative residual) are
    NaN. Point units from ``POINT:UNITS`` (mm, cm or m; anything else is a DataFormatError).
    """
    ezc3d = _ezc3d()
    source = os.fspath(path)
    if not os.path.isfile(source):
        raise FileNotFoundError(source)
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
    xyz = np.moveaxis(pts[:3], (0, 1, 2), (2, 1, 0)) * scale  # (n, m, 3)
    residuals = c["data"].get("meta_points", {}).get("residuals") if isinstance(c["data"], dict) else None
    if residuals is not None:
        res = np.asarray(residuals, dtype=np.float64)  # (1, m, n)
        if res.shape == (1, pts.shape[1], pts.shape[2]):
            xyz[(res[0] < 0).T] = np.nan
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
