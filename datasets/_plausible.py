"""Plausibility of marker positions against their declared length unit (TRC, C3D, CSU)."""

from __future__ import annotations

import warnings

import numpy as np

from .errors import DataFormatError, DataWarning

#: Median marker distance from the laboratory origin (m) beyond which the unit looks wrong (a
#: warning: an outdoor capture may lie far from its origin; the spread decides).
MAX_ORIGIN_DISTANCE = 50.0
#: Median spread of a frame's markers about their centroid (m): more is no human body.
MAX_SPREAD = 5.0
#: Median spread (m) below which the markers look like metres read as millimetres (a warning).
MIN_SPREAD = 0.01


def check_marker_scale(source: str, positions, unit: str, line: int | None, field: str | None) -> None:
    """Check that markers (positions (n, m, d) in m, NaN for missing) fit the declared `unit`.
    With three or more markers, a median spread beyond `MAX_SPREAD` m is a `DataFormatError`
    and one under `MIN_SPREAD` m a `DataWarning`; a median distance from the origin beyond
    `MAX_ORIGIN_DISTANCE` m is a `DataWarning`."""
    p = np.asarray(positions, dtype=float)
    if p.size == 0 or not np.isfinite(p).any():
        return
    seen = np.isfinite(p).all(axis=-1)
    distance = float(np.median(np.linalg.norm(p[seen], axis=-1)))
    hint = f"with the declared unit {unit!r}; the numbers look like another unit (mm, cm or m): fix the unit"
    spread = _spread(p, seen) if p.shape[1] >= 3 else None
    if spread is not None and spread > MAX_SPREAD:
        raise DataFormatError(source, line, field, f"the markers spread a median {spread:.4g} m about their centre, more "
                              f"than a human body ({MAX_SPREAD:g} m), {hint}")  # fmt: skip
    if spread is not None and spread < MIN_SPREAD:
        warnings.warn(DataWarning(source, line, field, f"the markers spread a median {spread * 1e3:.3g} mm about their "
                                  f"centre, less than {MIN_SPREAD * 1e3:g} mm, {hint}"), stacklevel=3)  # fmt: skip
    if distance > MAX_ORIGIN_DISTANCE:
        warnings.warn(DataWarning(source, line, field, f"the markers lie a median {distance:.4g} m from the origin, beyond "
                                  f"{MAX_ORIGIN_DISTANCE:g} m, {hint}"), stacklevel=3)  # fmt: skip


def _spread(p, seen) -> float | None:
    """Median over frames with two or more markers of the largest distance to their centroid (m)."""
    frames = seen.sum(axis=1) >= 2
    if not frames.any():
        return None
    q = np.where(seen[..., None], p, np.nan)[frames]
    centre = np.nanmean(q, axis=1, keepdims=True)
    return float(np.median(np.nanmax(np.linalg.norm(q - centre, axis=-1), axis=1)))
