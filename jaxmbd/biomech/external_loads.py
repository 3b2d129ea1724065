"""Measured external loads (ground reactions) as the planar model applies them.

With an ExternalLoads file each `<ExternalForce>` is applied as OpenSim applies it: its force,
point and torque columns found by their identifiers, the force (and torque) expressed in
`force_expressed_in_body`, the point in `point_expressed_in_body` (the applied body's origin
when there is no point), every signal interpolated by the natural cubic spline OpenSim uses
(linear with 2 or 3 samples). Without one, the force groups of the file (`read_grf`) are applied
each to the body nearest its centre of pressure during stance, and the report says so.
The planar model keeps the sagittal parts: Fx, Fy at (px, py) and the torque about z.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxmbd.datasets import ExternalLoad, natural_spline, read_grf
from jaxmbd.datasets.errors import DataFormatError
from jaxmbd.datasets.grf import identifier_columns
from jaxmbd.datasets.opensim import parse_storage

from .sagittal import SagittalModel

#: Vertical force (N) above which a force group counts as in stance when it is matched to a foot.
STANCE_FORCE = 20.0


@dataclasses.dataclass(frozen=True)
class PlanarLoad:
    """One applied load at the analysis times: `body` (OpenSim body), `force` (n, 2) N and
    `point` (n, 2) m in the ground frame, `torque` (n,) N m about z; `name` from the file."""

    name: str
    body: str
    force: np.ndarray
    point: np.ndarray
    torque: np.ndarray


def _interpolate(time, values, at):
    """OpenSim's interpolation of load data: natural cubic spline (4+ samples), else linear."""
    if len(time) >= 4:
        return natural_spline(time, values, 3)(at)
    if len(time) == 1:
        return np.broadcast_to(values[0], (len(at),) + values.shape[1:]).copy()
    return np.stack([np.interp(at, time, values[:, k]) for k in range(values.shape[1])], axis=-1)


def _body_frames(sag: SagittalModel, bodies, c):
    """{body: (R (n, 3, 3), origin (n, 3))} in ground at coordinates c (n, ncoord)."""
    transforms = sag.kinematics.transforms(c)
    return {b: transforms[b] for b in set(bodies) - {"ground"}}


def applied_loads(sag: SagittalModel, data_path, forces: list[ExternalLoad], times, c, source: str) -> list[PlanarLoad]:
    """`PlanarLoad`s of `forces` (ExternalLoads entries) from the storage `data_path` at the
    analysis `times` (n,) with coordinates c (n, ncoord).

    **Raises:** `DataFormatError` naming the file and column (or the xml element) for an
    identifier that matches no three columns, a body the model lacks, a NaN in a used column,
    or analysis times outside the data.
    """
    parsed = parse_storage(data_path)
    st = parsed.storage
    time = np.asarray(st.time)
    if times[0] < time[0] - 1e-9 or times[-1] > time[-1] + 1e-9:
        raise DataFormatError(
            st.source, None, "time",
            f"the loads cover {time[0]:.4g}-{time[-1]:.4g} s but the analysis runs {times[0]:.4g}-{times[-1]:.4g} s: "
            "set the time range (--t0/--t1) inside both files",
        )  # fmt: skip
    active = [f for f in forces if not f.disabled]
    for f in active:
        for body in (f.applied_to_body, f.force_expressed_in_body, f.point_expressed_in_body):
            if body != "ground" and body not in sag.osim.bodies:
                raise DataFormatError(source, f.line, f.name, f"ExternalForce {f.name!r} names body {body!r}, which the model {sag.osim.name!r} lacks")
    frames: dict = {}

    def frame(body):
        """(R (n, 3, 3), origin (n, 3)) of `body` in ground, computed when a load first needs it."""
        if body not in frames:
            frames.update(_body_frames(sag, [b for f in active for b in (f.applied_to_body, f.force_expressed_in_body, f.point_expressed_in_body)], c))
        return frames[body]

    def columns(identifier, what, f):
        """The three storage columns of `identifier` (None for no identifier), checked."""
        if not identifier:
            return None
        cols = identifier_columns(st.columns, identifier)
        if not cols:
            raise DataFormatError(st.source, parsed.label_line, identifier + "x",
                                  f"ExternalForce {f.name!r} ({source}): no three {what} columns start with {identifier!r}")  # fmt: skip
        bad = np.argwhere(~np.isfinite(st.data[:, cols]))
        if bad.size:
            i, k = bad[0]
            raise DataFormatError(st.source, st.row_lines[i], st.columns[cols[k]], f"NaN at t = {time[i]:.6g} s in a load column")
        return cols

    wanted = [[columns(f.force_identifier, "force", f), columns(f.torque_identifier, "torque", f), columns(f.point_identifier, "point", f)]
              for f in active]  # fmt: skip
    used = sorted({k for cols in wanted for c in cols if c is not None for k in c})
    at_times = dict(zip(used, _interpolate(time, st.data[:, used], times).T)) if used else {}  # every used column in one spline

    def signal(cols):
        return None if cols is None else np.stack([at_times[k] for k in cols], axis=-1)

    def in_ground(vectors, body, point=False):
        if body == "ground":
            return vectors
        r, p = frame(body)
        out = np.einsum("nij,nj->ni", r, vectors)
        return out + p if point else out

    out = []
    for f, (force_cols, torque_cols, point_cols) in zip(active, wanted):
        force, torque, point = signal(force_cols), signal(torque_cols), signal(point_cols)
        force = np.zeros((len(times), 3)) if force is None else in_ground(force, f.force_expressed_in_body)
        torque = np.zeros((len(times), 3)) if torque is None else in_ground(torque, f.force_expressed_in_body)
        if point is None:
            point = frame(f.applied_to_body)[1] if f.applied_to_body != "ground" else np.zeros((len(times), 3))
        else:
            point = in_ground(point, f.point_expressed_in_body, point=True)
        out.append(PlanarLoad(f.name, f.applied_to_body, force[:, :2], point[:, :2], torque[:, 2]))
    return out


def loads_by_nearest_body(sag: SagittalModel, grf_path, times, c) -> tuple[list[ExternalLoad], list[str]]:
    """ExternalLoad entries for the force groups of a GRF file without an ExternalLoads xml:
    each group goes to the body whose centre of mass is nearest its centre of pressure, on
    average over the analysis samples where the group's force exceeds `STANCE_FORCE` N.
    **Returns** (entries, notes saying what was assigned)."""
    grf = read_grf(grf_path)
    time = np.asarray(grf.time)
    bodies = [b for b in sag.osim.bodies if sag.osim.bodies[b].mass > 0] or list(sag.osim.bodies)
    frames = _body_frames(sag, bodies, c)
    com = {b: p + np.einsum("nij,j->ni", r, sag.osim.bodies[b].com) for b, (r, p) in frames.items()}
    entries, notes = [], []
    inside = (times >= time[0] - 1e-9) & (times <= time[-1] + 1e-9)
    for key, g in grf.groups.items():
        force = _interpolate(time, np.asarray(g.force), times[inside])
        point = _interpolate(time, np.asarray(g.point), times[inside])
        stance = np.linalg.norm(force, axis=1) > STANCE_FORCE
        if not stance.any():
            notes.append(f"{grf.source}: force group {g.force_identifier!r} never exceeds {STANCE_FORCE:g} N and is not applied")
            continue
        distance = {b: float(np.mean(np.linalg.norm(com[b][inside][stance] - point[stance], axis=1))) for b in bodies}
        body = min(distance, key=distance.__getitem__)
        entries.append(ExternalLoad(
            name=key or "ground_force", applied_to_body=body, force_identifier=g.force_identifier,
            point_identifier=g.point_identifier, torque_identifier=g.torque_identifier if np.any(g.torque) else "",
        ))  # fmt: skip
        notes.append(
            f"{grf.source}: no ExternalLoads file; force group {g.force_identifier!r} is applied to {body!r}, the body "
            f"nearest its centre of pressure in stance (mean {distance[body]:.3f} m); give the ExternalLoads xml to set it"
        )
    return entries, notes
