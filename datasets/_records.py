"""Frozen, typed records returned by the readers (host-side NumPy, float64, read-only arrays).

Every record has ``time`` (n,) s, ``columns`` (names), ``data`` (n, ncol), ``units`` (one per
column), ``source`` (file path), ``header`` (metadata from the file) and ``column(name)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from collections.abc import Mapping

import numpy as np

_AXES = ("x", "y", "z")


class _Columns:
    """Named-column access shared by the records."""

    time: np.ndarray
    columns: tuple[str, ...]
    data: np.ndarray
    units: tuple[str, ...]

    def column(self, name: str) -> np.ndarray:
        """Column ``name`` as an (n,) array."""
        try:
            k = self.columns.index(name)
        except ValueError:
            raise KeyError(f"no column {name!r}; columns are {list(self.columns)}") from None
        return self.data[:, k]

    def unit(self, name: str) -> str:
        """Unit of column ``name`` ('' where unknown)."""
        if name not in self.columns:
            raise KeyError(f"no column {name!r}")
        return self.units[self.columns.index(name)]

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.time.shape[0])


@dataclass(frozen=True, eq=False)
class _Table(_Columns):
    """The fields every column table has (see the module docstring)."""

    time: np.ndarray
    columns: tuple[str, ...]
    data: np.ndarray
    units: tuple[str, ...]
    source: str
    header: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))


@dataclass(frozen=True, eq=False)
class Storage(_Table):
    """An OpenSim ``.mot``/``.sto`` table, values exactly as in the file.

    ``time`` (n,) s; ``data`` (n, ncol) in the file's units (angles in degrees when
    ``in_degrees`` is True); ``units`` inferred from column names and ``inDegrees``;
    ``in_degrees`` is None when the header does not say; ``row_lines`` the file line of each row.
    """

    title: str = ""
    in_degrees: bool | None = None
    comments: tuple[str, ...] = ()
    row_lines: tuple[int, ...] = ()


@dataclass(frozen=True, eq=False)
class AnalogData(_Table):
    """Analog channels (C3D): ``time`` (n,) s, ``data`` (n, nchannels) in ``units``, ``rate`` Hz."""

    rate: float = float("nan")


@dataclass(frozen=True, eq=False)
class MarkerTrajectory(_Columns):
    """Marker positions in metres, in the file's laboratory axes.

    ``time`` (n,) s; ``names`` (m,); ``positions`` (n, m, 3) m with NaN for a missing marker;
    ``rate`` Hz; ``header`` the file's header (``Units`` is the unit converted from).
    ``columns``/``data``/``units`` give the flat view ``<name>_x``, ``<name>_y``, ``<name>_z``.
    """

    time: np.ndarray
    names: tuple[str, ...]
    positions: np.ndarray
    rate: float
    source: str
    header: Mapping[str, str]
    analog: AnalogData | None = None

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(f"{n}_{a}" for n in self.names for a in _AXES)

    @property
    def data(self) -> np.ndarray:
        return self.positions.reshape(self.positions.shape[0], -1)

    @property
    def units(self) -> tuple[str, ...]:
        return ("m",) * (3 * len(self.names))

    def marker(self, name: str) -> np.ndarray:
        """Positions of marker ``name``, (n, 3) m."""
        try:
            return self.positions[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"no marker {name!r}; markers are {list(self.names)}") from None

    @property
    def missing(self) -> np.ndarray:
        """(n, m) bool: marker missing (any coordinate NaN) in that frame."""
        return np.asarray(np.isnan(self.positions).any(axis=2))


@dataclass(frozen=True, eq=False)
class ForceGroup:
    """One applied ground reaction (a foot or a plate), all in the ground frame.

    ``force`` (n, 3) N, ``point`` (n, 3) m (centre of pressure), ``torque`` (n, 3) N m;
    ``key`` is the column prefix ("", "1", "l", "r", ...); ``body`` from ExternalLoads, or None.
    """

    key: str
    force: np.ndarray
    point: np.ndarray
    torque: np.ndarray
    force_identifier: str
    point_identifier: str
    torque_identifier: str
    body: str | None = None


@dataclass(frozen=True, eq=False)
class GroundReactions(_Table):
    """A ground reaction ``.mot``: the whole table plus its force groups keyed by prefix."""

    groups: Mapping[str, ForceGroup] = field(default_factory=lambda: MappingProxyType({}))
    title: str = ""

    def group(self, key: str) -> ForceGroup:
        """The group with prefix ``key``, or the one applied to body ``key`` (e.g. 'calcn_r')."""
        if key in self.groups:
            return self.groups[key]
        for g in self.groups.values():
            if g.body == key:
                return g
        raise KeyError(f"no force group or body {key!r}; groups are {list(self.groups)}")


@dataclass(frozen=True, eq=False)
class ExternalLoad:
    """One ``<ExternalForce>`` of an OpenSim ExternalLoads ``.xml``."""

    name: str
    applied_to_body: str
    force_identifier: str
    point_identifier: str
    torque_identifier: str
    force_expressed_in_body: str = "ground"
    point_expressed_in_body: str = "ground"
    disabled: bool = False
    datafile: str | None = None
    data_source_name: str = ""
    line: int | None = None


@dataclass(frozen=True, eq=False)
class ExternalLoadsFile:
    """An OpenSim ExternalLoads ``.xml``: its ``forces`` in file order (several may act on one
    body), ``datafile`` (the data file resolved against the xml's folder, or None) and
    ``source`` (the xml)."""

    forces: tuple[ExternalLoad, ...]
    datafile: str | None
    source: str


@dataclass(frozen=True, eq=False)
class PlanarGaitTrial(_Columns):
    """A Cleveland State planar trial: sagittal markers and one force plate, SI, x forward, y up.

    ``markers`` (n, m, 2) m (NaN where missing, kept); ``force`` (n, 2) N [Fx, Fy];
    ``moment`` (n,) N m (Mz about the global origin); ``cop`` (n,) m, x = Mz / Fy, NaN where
    |Fy| < ``cop_threshold`` N; ``missing`` (n, m, 2) bool marks the NaN marker values.
    """

    time: np.ndarray
    columns: tuple[str, ...]
    data: np.ndarray
    units: tuple[str, ...]
    source: str
    header: Mapping[str, str]
    marker_names: tuple[str, ...]
    markers: np.ndarray
    force: np.ndarray
    moment: np.ndarray
    cop: np.ndarray
    cop_threshold: float
    plate: str

    @property
    def missing(self) -> np.ndarray:
        return np.isnan(self.markers)

    @property
    def n_missing(self) -> int:
        """Number of missing (NaN) marker values (each coordinate counts)."""
        return int(self.missing.sum())

    @property
    def missing_times(self) -> np.ndarray:
        """Times (s) of the frames with any missing marker value."""
        return self.time[self.missing.any(axis=(1, 2))]

    def marker(self, name: str) -> np.ndarray:
        """Positions of marker ``name``, (n, 2) m."""
        try:
            return self.markers[:, self.marker_names.index(name)]
        except ValueError:
            raise KeyError(f"no marker {name!r}; markers are {list(self.marker_names)}") from None

    @property
    def rate(self) -> float:
        """Sample rate, Hz (from the mean time step)."""
        return float((self.n - 1) / (self.time[-1] - self.time[0])) if self.n > 1 else float("nan")
