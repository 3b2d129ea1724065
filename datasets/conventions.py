"""The engine's one convention, and explicit conversions to and from OpenSim's.

Engine: SI units, angles in radians, knee flexion positive, sagittal plane with x forward and
y up. OpenSim coordinate files are in degrees when ``inDegrees=yes``, and some OpenSim models
define ``knee_angle_*`` with flexion negative (table :data:`OPENSIM_KNEE_FLEXION_SIGN`).
Translations (``pelvis_tx``, ``pelvis_ty``, ...) are metres in both and are never scaled.
"""

from __future__ import annotations

import dataclasses
import math
import re
from types import MappingProxyType

import numpy as np

from ._records import MarkerTrajectory, Storage
from ._text import readonly

ENGINE_CONVENTION = "SI units, radians, knee flexion positive, sagittal plane x forward, y up"

#: sign of knee flexion in each model's ``knee_angle_r``/``knee_angle_l`` coordinate
#: (-1: flexion is negative, so the engine value is the negated OpenSim value).
OPENSIM_KNEE_FLEXION_SIGN = MappingProxyType(
    {
        "gait10dof18musc": -1,  # planar 10-dof gait model (subject01 walk): knee range about -120..10 deg
        "gait2354": -1,
        "gait2392": -1,
        "rajagopal2015": +1,  # knee_angle in 0..120 deg, flexion positive
        "engine": +1,  # already in the engine's convention (identity)
    }
)

_KNEE = re.compile(r"^knee_angle(_[rl])?$")
_KNEE_MOMENT = re.compile(r"^knee_angle(_[rl])?_moment$")
_TRANSLATION = re.compile(r"(^|_)t[xyz]$")


def knee_flexion_sign(model: str) -> int:
    """+1 or -1 from :data:`OPENSIM_KNEE_FLEXION_SIGN` (ValueError for an unknown model)."""
    try:
        return OPENSIM_KNEE_FLEXION_SIGN[model.lower()]
    except KeyError:
        raise ValueError(f"unknown model {model!r}: known are {sorted(OPENSIM_KNEE_FLEXION_SIGN)}") from None


def _is_angle(name: str, unit: str) -> bool:
    return unit not in ("m", "N", "N m") and not _TRANSLATION.search(name)


def _rebuild(st: Storage, data: np.ndarray, units, in_degrees: bool, convention: str) -> Storage:
    header = dict(st.header)
    for k in list(header):
        if k.lower() == "indegrees":
            del header[k]
    header["inDegrees"] = "yes" if in_degrees else "no"
    header["convention"] = convention
    return dataclasses.replace(
        st, data=readonly(data), units=tuple(units), in_degrees=in_degrees, header=MappingProxyType(header)
    )


def _convert_angles(storage: Storage, knee_sign: int, scale: float, unit: str):
    """(data, units) with every angle column times `scale` (and the knee columns times
    `knee_sign`, exact: it is +-1) and labelled `unit`; translations untouched."""
    data = np.array(storage.data, dtype=np.float64)
    units = list(storage.units)
    for k, (name, old) in enumerate(zip(storage.columns, storage.units)):
        if _is_angle(name, old):
            data[:, k] *= scale * (knee_sign if _KNEE.match(name) else 1)
            units[k] = unit
    return data, units


def opensim_coordinates_to_engine(storage: Storage, model: str = "gait10dof18musc", *, in_degrees: bool | None = None) -> Storage:
    """OpenSim coordinates (IK ``.mot``) -> engine convention (radians, knee flexion positive).

    Angles (every column but translations ``*_tx``/``*_ty``/``*_tz``) are converted deg -> rad
    when the file is in degrees (``storage.in_degrees``, or ``in_degrees`` where the header
    does not say); ``knee_angle_r``/``knee_angle_l`` are multiplied by the model's sign.
    """
    deg = storage.in_degrees if in_degrees is None else in_degrees
    if deg is None:
        raise ValueError(f"{storage.source}: the header has no inDegrees; pass in_degrees=True or False")
    data, units = _convert_angles(storage, knee_flexion_sign(model), math.pi / 180.0 if deg else 1.0, "rad")
    return _rebuild(storage, data, units, False, "engine")


def engine_coordinates_to_opensim(storage: Storage, model: str = "gait10dof18musc", *, in_degrees: bool = True) -> Storage:
    """Inverse of :func:`opensim_coordinates_to_engine`: knee sign back, rad -> deg if ``in_degrees``."""
    if storage.in_degrees:
        raise ValueError(f"{storage.source}: engine coordinates are in radians, but in_degrees is set")
    scale, unit = (180.0 / math.pi, "deg") if in_degrees else (1.0, "rad")
    data, units = _convert_angles(storage, knee_flexion_sign(model), scale, unit)
    return _rebuild(storage, data, units, in_degrees, "opensim")


def opensim_generalized_forces_to_engine(storage: Storage, model: str = "gait10dof18musc") -> Storage:
    """OpenSim ID ``.sto`` -> engine signs: ``knee_angle_*_moment`` times the model's knee sign
    (a moment positive along +knee_angle becomes positive along knee flexion). N, N m kept."""
    sign = knee_flexion_sign(model)
    data = np.array(storage.data, dtype=np.float64)
    for k, name in enumerate(storage.columns):
        if _KNEE_MOMENT.match(name):
            data[:, k] *= sign
    return _rebuild(storage, data, storage.units, False, "engine")


def engine_generalized_forces_to_opensim(storage: Storage, model: str = "gait10dof18musc") -> Storage:
    """Inverse of :func:`opensim_generalized_forces_to_engine` (the same sign flip)."""
    out = opensim_generalized_forces_to_engine(storage, model)
    return _rebuild(out, out.data, out.units, False, "opensim")


_AXIS = {"x": 0, "y": 1, "z": 2}


def sagittal(markers: MarkerTrajectory, forward: str = "x", up: str = "y") -> np.ndarray:
    """Marker positions in the engine's sagittal plane, (n, m, 2) m: [forward, up].

    ``forward``/``up`` name the laboratory axes, optionally negated ("-z"); OpenSim TRC files
    are x forward, y up (the default); many C3D labs are y forward, z up.
    """

    def pick(spec: str) -> np.ndarray:
        s = spec.strip().lower()
        neg = s.startswith("-")
        a = s.lstrip("+-")
        if a not in _AXIS:
            raise ValueError(f"axis {spec!r} must be x, y or z, optionally signed")
        v = markers.positions[:, :, _AXIS[a]]
        return -v if neg else v

    if forward.strip("+-").lower() == up.strip("+-").lower():
        raise ValueError("forward and up must be different axes")
    return np.stack([pick(forward), pick(up)], axis=-1)
