"""Guards against silent wrong answers of gait analyses: each finds a result no human motion
gives and says what most likely caused it. Errors stop the analysis (`PlausibilityError`);
warnings are returned as text for the report.
"""

from __future__ import annotations

import numpy as np

from .legs import joint_centre, leg_chains
from .sagittal import SagittalModel

#: Human segment lengths (m, joint centre to joint centre) outside which a warning is given.
SEGMENT_RANGE = {"thigh": (0.2, 0.7), "shank": (0.2, 0.7)}
#: Shorter than this (m), a thigh or shank means the model's joint locations were not read.
BROKEN_SEGMENT = 0.05
#: Net joint moment per body mass (N m/kg) beyond which a result is refused.
MAX_MOMENT_PER_KG = 20.0
#: Mean pelvis residual force (in body weights) beyond which a warning is given.
MAX_RESIDUAL_BW = 1.0
#: Model mass / mean vertical GRF over whole strides outside this range gives a warning.
MASS_RATIO_RANGE = (0.8, 1.25)
#: A ground reaction beyond this many body weights is refused (landing from a jump: about 8).
MAX_GRF_BW = 15.0


class PlausibilityError(ValueError):
    """A result outside what human motion gives; the message names the quantity, the time and
    the likely cause."""


def check_segments(sag: SagittalModel) -> list[str]:
    """Thigh and shank lengths of each leg (`legs.leg_chains`): a warning outside
    `SEGMENT_RANGE`; a `PlausibilityError` below `BROKEN_SEGMENT` (joint locations lost)."""
    notes = []
    try:
        chains = leg_chains(sag)
    except ValueError:  # not a gait model: nothing to check
        return []
    for chain in chains:
        for name, proximal, distal in zip(("thigh", "shank"), chain, chain[1:]):
            length = float(np.linalg.norm(joint_centre(sag, distal) - joint_centre(sag, proximal)))
            low, high = SEGMENT_RANGE[name]
            where = f"{sag.osim.source}: {name} {proximal!r} ({sag.bodies[sag.names.index(proximal)].joint} to " \
                    f"{sag.bodies[sag.names.index(distal)].joint})"  # fmt: skip
            if length < BROKEN_SEGMENT:
                raise PlausibilityError(f"{where} is {length:.3f} m long: the model's joint locations were not read as "
                                        "intended (or the model is not a human leg)")  # fmt: skip
            if not low <= length <= high:
                notes.append(f"{where} is {length:.3f} m long, outside the human range {low}-{high} m: check the model's scaling")
    return notes


def check_moments(time, columns, values, mass: float) -> None:
    """Refuse a net joint moment beyond `MAX_MOMENT_PER_KG` N m/kg of `mass` kg, or a
    non-finite result, naming the column and the time."""
    values = np.asarray(values)
    bad = np.argwhere(~np.isfinite(values))
    if bad.size:
        i, k = bad[0]
        raise PlausibilityError(f"{columns[k]} is not finite at t = {time[i]:.4g} s")
    if mass <= 0:
        return
    for k, col in enumerate(columns):
        if not col.endswith("_moment"):
            continue
        i = int(np.argmax(np.abs(values[:, k])))
        per_kg = abs(values[i, k]) / mass
        if per_kg > MAX_MOMENT_PER_KG:
            raise PlausibilityError(
                f"{col} reaches {values[i, k]:.4g} N m ({per_kg:.3g} N m/kg of {mass:.4g} kg) at t = {time[i]:.4g} s, beyond "
                f"{MAX_MOMENT_PER_KG:g} N m/kg: angles read in the wrong unit (see --in-degrees), a coordinate or load "
                "file that does not belong to this model, or the wrong body mass"
            )


def check_residuals(force_columns, forces, mass: float, gravity: float) -> list[str]:
    """Warn when the pelvis residual force (N; (n, k) for the root's translational coordinates)
    averages more than `MAX_RESIDUAL_BW` body weights."""
    if mass <= 0 or not force_columns:
        return []
    mean = float(np.mean(np.linalg.norm(np.asarray(forces), axis=1)))
    weight = mass * gravity
    if mean > MAX_RESIDUAL_BW * weight:
        return [f"the residual force on {', '.join(force_columns)} averages {mean:.4g} N, {mean / weight:.2g} body weights: "
                "the loads may be applied to the wrong bodies, missing, or in the wrong frame"]  # fmt: skip
    return []


def check_mass(model_mass: float, time, vertical_force, heel_strikes, gravity: float) -> list[str]:
    """Warn when the model mass differs from the trial's mean vertical ground reaction / g over
    whole strides (`heel_strikes` of one foot, s) by more than `MASS_RATIO_RANGE`."""
    if len(heel_strikes) < 2 or model_mass <= 0:
        return []
    t0, t1 = heel_strikes[0], heel_strikes[-1]
    inside = (time >= t0) & (time <= t1)
    if inside.sum() < 10:
        return []
    measured = float(np.mean(np.asarray(vertical_force)[inside])) / gravity
    ratio = model_mass / measured if measured > 0 else np.inf
    low, high = MASS_RATIO_RANGE
    if not low <= ratio <= high:
        return [f"the model's mass ({model_mass:.4g} kg) is {ratio:.2g} times the mass the ground reactions carry over "
                f"{len(heel_strikes) - 1} whole stride(s) {t0:.3f}-{t1:.3f} s ({measured:.4g} kg): wrong model, wrong subject, "
                "or forces in other units"]  # fmt: skip
    return []


def check_ground_reactions(source: str, time, force, mass: float, gravity: float) -> None:
    """Refuse a ground reaction (`force` (n, d) N at `time` (n,) s, from file `source`) whose
    magnitude exceeds `MAX_GRF_BW` body weights of `mass` kg: forces in other units or not
    ground reactions."""
    if mass <= 0 or len(time) == 0:
        return
    magnitude = np.linalg.norm(np.asarray(force, dtype=float), axis=-1)
    i = int(np.argmax(magnitude))
    weights = magnitude[i] / (mass * gravity)
    if weights > MAX_GRF_BW:
        raise PlausibilityError(f"{source}: the ground reaction reaches {magnitude[i]:.4g} N ({weights:.3g} body weights of "
                                f"{mass:.4g} kg) at t = {time[i]:.4g} s, beyond {MAX_GRF_BW:g}: forces in other units "
                                "(kN, or N per kg), the wrong columns, or the wrong body mass")  # fmt: skip


def check_finite_output(path, columns, values) -> None:
    """Refuse to write a result (values (n, ncol)) with a NaN or inf, naming the file and column."""
    bad = np.argwhere(~np.isfinite(np.asarray(values, dtype=float)))
    if bad.size:
        i, k = bad[0]
        raise PlausibilityError(f"{path}: not written: column {columns[k]!r} is not finite in row {i + 1} "
                                f"({len(bad)} value(s) in all); please report it with the input files")  # fmt: skip
