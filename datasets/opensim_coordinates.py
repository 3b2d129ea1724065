"""Coordinates of a trial for an OpenSim model: columns matched to the model's coordinates,
angles in radians, one rule for the unit in every route.

Column labels are coordinate names (``knee_angle_r``) or OpenSim 4 state paths
(``/jointset/knee_r/knee_angle_r/value``); speed and other state columns are ignored.
Coordinates the file lacks are held at their default value, as OpenSim's tools do (the record
lists them). Only rotational coordinates are converted from degrees, as OpenSim converts them.

The unit of the angles comes, in this order, from the caller's option (``--in-degrees``), the
header's ``inDegrees``, the setup's ``coordinates_in_degrees``, a header comment such as
"Angles are in degrees.", and, when none of these says, from the data only when that is
unambiguous: a rotational coordinate beyond 2 pi can only be degrees. Otherwise the reader stops
and asks for the option. Whatever the source, angles beyond 2 pi read as radians, for a
coordinate whose model range lies within +-2 pi, are refused as a unit mix-up.
"""

from __future__ import annotations

import dataclasses
import math
import re
import warnings

import numpy as np

from ._records import Storage
from .errors import DataFormatError, DataWarning
from .osim import ROTATIONAL, OsimModel

_STATE_PATH = re.compile(r"^/?(?:.*/)?(?P<coordinate>[^/]+)/(?P<kind>value|speed)$")
_COMMENT = re.compile(r"angles?\s+(?:are\s+)?(?:in\s+)?(?P<unit>degrees|radians)", re.IGNORECASE)


@dataclasses.dataclass(frozen=True, eq=False)
class TrialCoordinates:
    """``time`` (n,) s and ``values`` (n, ncoord) rad or m, one column per model coordinate in
    the model's order (``names``); ``columns`` {coordinate: file column}; ``missing`` the
    coordinates held at their default value; ``in_degrees`` how the file's angles were read
    and ``unit_source`` what said so; ``source`` the file."""

    time: np.ndarray
    values: np.ndarray
    names: tuple[str, ...]
    columns: dict[str, str]
    missing: tuple[str, ...]
    in_degrees: bool
    unit_source: str
    source: str


def coordinate_of_label(label: str) -> tuple[str, str]:
    """(coordinate, "value" or "speed") of a column label: a plain name is a value."""
    m = _STATE_PATH.match(label)
    if m:
        return m["coordinate"], m["kind"]
    return label, "value"


def comment_unit(storage: Storage) -> bool | None:
    """True/False when a header comment says the angles are in degrees/radians, else None."""
    for line in (storage.title, *storage.comments):
        m = _COMMENT.search(line or "")
        if m:
            return m["unit"].lower() == "degrees"
    return None


def angle_unit(storage: Storage, rotational: list[int], *, option: bool | None = None, setup: bool | None = None) -> tuple[bool, str]:
    """(in_degrees, source) for the rotational columns (indices into `storage.columns`),
    by the rule of the module docstring. **Raises:** `DataFormatError` when nothing decides."""
    if option is not None:
        return option, "the in_degrees option (--in-degrees)"
    if storage.in_degrees is not None:
        return storage.in_degrees, "the header's inDegrees"
    if setup is not None:
        return setup, "the setup's coordinates_in_degrees"
    said = comment_unit(storage)
    if said is not None:
        return said, "a header comment"
    largest = float(np.nanmax(np.abs(storage.data[:, rotational]))) if rotational else 0.0
    if largest > 2 * math.pi:
        return True, f"the data (a rotational coordinate reaches {largest:.3g}, beyond 2 pi)"
    raise DataFormatError(
        storage.source, None, "inDegrees",
        "nothing says whether the angles are in degrees or radians (no inDegrees in the header, no setup or comment "
        f"says, and the largest angle, {largest:.3g}, fits either): pass --in-degrees yes or no (in_degrees=True/False)",
    )  # fmt: skip


def read_coordinates(storage: Storage, osim: OsimModel, *, in_degrees: bool | None = None,
                     setup_in_degrees: bool | None = None) -> TrialCoordinates:  # fmt: skip
    """The model's coordinates from a storage (IK ``.mot`` or states ``.sto``), SI units.

    **Raises:** `DataFormatError` naming file, line and column for a column given twice (name
    and state path), a NaN in a used column, a file with none of the model's coordinates, an
    undecidable or implausible angle unit (see the module docstring).
    """
    names = tuple(osim.coordinates)
    found: dict[str, int] = {}
    for k, label in enumerate(storage.columns):
        coordinate, kind = coordinate_of_label(label)
        if kind != "value" or coordinate not in osim.coordinates:
            continue
        if coordinate in found:
            raise DataFormatError(storage.source, None, label, f"coordinate {coordinate!r} is given twice (also as {storage.columns[found[coordinate]]!r})")
        found[coordinate] = k
    if not found:
        raise DataFormatError(
            storage.source, None, None,
            f"no column is a coordinate of the model {osim.name!r} ({osim.source}); the columns are "
            f"{list(storage.columns)[:8]}{' ...' if len(storage.columns) > 8 else ''} and the model's coordinates "
            f"{list(names)[:8]}{' ...' if len(names) > 8 else ''}",
        )  # fmt: skip
    rotational = [k for c, k in found.items() if osim.coordinates[c].motion_type == ROTATIONAL]
    deg, source = angle_unit(storage, rotational, option=in_degrees, setup=setup_in_degrees)
    values = np.empty((storage.n, len(names)))
    missing = []
    for j, name in enumerate(names):
        coordinate = osim.coordinates[name]
        if name not in found:
            values[:, j] = coordinate.default_value
            missing.append(name)
            continue
        column = storage.data[:, found[name]]
        bad = np.flatnonzero(~np.isfinite(column))
        if bad.size:
            line = storage.row_lines[bad[0]] if storage.row_lines else None
            raise DataFormatError(storage.source, line, storage.columns[found[name]], f"NaN at t = {storage.time[bad[0]]:.6g} s: coordinates must be complete")
        if coordinate.motion_type == ROTATIONAL:
            _check_angles(storage, found[name], coordinate, deg, source)
            column = np.deg2rad(column) if deg else column
        values[:, j] = column
    largest = float(np.max(np.abs(storage.data[:, rotational]))) if rotational else 0.0
    if deg and 0 < largest <= 2 * math.pi:
        warnings.warn(DataWarning(
            storage.source, None, None,
            f"{source} says degrees, but no rotational coordinate exceeds {largest:.3g} deg, as if they were radians; "
            "if so, pass --in-degrees no",
        ), stacklevel=2)  # fmt: skip
    if missing:
        warnings.warn(DataWarning(
            storage.source, None, None,
            f"{len(missing)} model coordinate(s) not in the file, held at their default values as OpenSim does: {', '.join(missing)}",
        ), stacklevel=2)  # fmt: skip
    return TrialCoordinates(
        np.asarray(storage.time, float), values, names, {c: storage.columns[k] for c, k in found.items()}, tuple(missing),
        deg, source, storage.source,
    )  # fmt: skip


def _check_angles(storage: Storage, k: int, coordinate, in_degrees: bool, source: str) -> None:
    largest = float(np.max(np.abs(storage.data[:, k])))
    bounded = max(abs(coordinate.range[0]), abs(coordinate.range[1])) <= 2 * math.pi + 1e-9
    if not in_degrees and bounded and largest > 2 * math.pi:
        raise DataFormatError(
            storage.source, None, storage.columns[k],
            f"{source} says radians, but {coordinate.name} reaches {largest:.4g}, beyond 2 pi and its model range "
            f"{coordinate.range[0]:.3g} to {coordinate.range[1]:.3g} rad: the file looks like degrees; pass --in-degrees yes",
        )  # fmt: skip
