"""The sagittal (x-y plane) multibody model of any OpenSim model, derived from its topology.

Every OpenSim body becomes a planar body, except that bodies joined by joints without
coordinates (welds, or custom joints whose axes are all constant) are lumped rigidly into one
(parallel-axis theorem, inertia rotated into the plane), and bodies welded to the ground are
dropped. A planar body's frame is the OpenSim frame of its root body, turned so that its axes
are the ground's in the model's default pose: its angle is the rotation about the ground z axis
from that pose.

Each OpenSim joint between two planar bodies becomes three drivers of the engine: the x and y
of the child frame's origin in the parent's frame (`relative_coordinate_driver`) and their
relative angle (`relative_angle_driver`), all functions of the OpenSim coordinates through the
model's exact forward kinematics, projected onto the plane. So nothing is assumed about joint
names, axes or signs: coupled translations (moving knee centres), oblique axes and coordinate
couplers enter as they are. The generalized force of an OpenSim coordinate c is the virtual
work of the driver reactions r: Q_c = sum_k r_k d g_k / d c over the driven joint quantities g.

Coordinates whose motion is not in the plane (hip adduction, subtalar inversion, ...) keep the
values they are given and shape the projected geometry, but their generalized forces are not
computed: `SagittalModel.in_plane` lists the coordinates whose forces are.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from jaxmbd import AbstractFunction, Model, ModelBuilder
from jaxmbd.datasets.osim import ROTATIONAL, OsimModel
from jaxmbd.geometry import rotate

from .opensim_kinematics import ModelKinematics

#: A rotational coordinate is in the plane when its joint axis, in the default pose, is within
#: this angle of the ground z axis; a translational one when its direction is within it of the
#: plane. Against OpenSim 4.6 on sagittal motions (tests/biomechanics/test_opensim_oracle.py), axes tilted by
#: 12-17 deg (ankles, the Walker knee, elbows) give moments within 0.2-3 % of peak; the 35 deg
#: metatarsophalangeal axes of the gait2354 family give 30-40 %, so they are left out.
IN_PLANE_TOLERANCE_DEG = 30.0


@dataclasses.dataclass(frozen=True)
class PlanarBody:
    """A rigid cluster of OpenSim bodies moving as one planar body.

    `name` is the root OpenSim body, `members` all lumped bodies, `parent` the planar parent
    ("ground" for the root), `joint` the OpenSim joint from the parent; `mass` kg, `izz` kg m^2
    about the centre of mass, `com` (2,) m from the root body's origin in the planar frame.
    """

    name: str
    members: tuple[str, ...]
    parent: str
    joint: str
    mass: float
    izz: float
    com: np.ndarray


@dataclasses.dataclass(frozen=True)
class PlanarStates:
    """Body coordinates of the planar model along a motion: `q`, `qd`, `qdd` (n, nbody, 3)
    [x m, y m, phi rad] of the centres of mass, and the driven joint quantities `g`, `gd`, `gdd`
    (n, njoint, 3) [x m, y m, angle rad] of each child frame in its parent's frame."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    g: np.ndarray
    gd: np.ndarray
    gdd: np.ndarray


#: Time step (s) of the finite differences that give the planar rates and accelerations.
TIME_STEP = 1e-4
#: Coordinate step (rad or m) of the finite differences that give d g / d c.
COORDINATE_STEP = 1e-6


class SagittalModel:
    """The planar model of an OpenSim model (see the module docstring).

    **Attributes:** `osim`, `kinematics` (`ModelKinematics`), `bodies` (`PlanarBody`s, parents
    first), `default_pose` {OpenSim body: (R (3, 3), origin (3,))} in ground at the default
    coordinates, `coordinates` (all OpenSim coordinate names, file order), `in_plane` (those whose
    generalized force the planar model gives), `axis_tilt_deg` {coordinate: angle of its axis
    from the plane's normal (rotational) or from the plane (translational) in the default pose}.
    """

    def __init__(self, osim: OsimModel):
        self.osim = osim
        self.kinematics = kin = ModelKinematics(osim)
        self.coordinates = kin.coordinates
        default = kin.transforms(kin.default)
        self.default_pose = default
        root_of: dict[str, str] = {"ground": "ground"}
        for body in kin.bodies:  # parents come first
            joint = kin.joint[body]
            root_of[body] = root_of[kin.parent[body]] if not joint.coordinates else body
        bodies = []
        for body in kin.bodies:
            if root_of[body] != body:
                continue
            members = tuple(b for b in kin.bodies if root_of[b] == body)
            bodies.append(self._lump(body, root_of[kin.parent[body]], kin.joint[body].name, members))
        self.bodies = tuple(bodies)
        self.names = tuple(b.name for b in bodies)
        self._index = {b.name: k for k, b in enumerate(bodies)}
        self.root_of = root_of
        self.axis_tilt_deg = self._axis_tilts()
        self.in_plane = tuple(c for c in self.coordinates if self.axis_tilt_deg[c] <= IN_PLANE_TOLERANCE_DEG)

    def _lump(self, root, parent, joint, members) -> PlanarBody:
        return PlanarBody(root, members, parent, joint, *self.lumped(members, root))

    def lumped(self, members: Sequence[str], owner: str) -> tuple[float, float, np.ndarray]:
        """(mass kg, izz kg m^2 about the common centre of mass, com (2,) m from `owner`'s origin)
        of OpenSim bodies `members` held rigidly in the default pose, in `owner`'s planar frame
        (ground axes at the default pose; inertias rotated into it, parallel-axis theorem)."""
        origin = self.default_pose[owner][1]
        parts = []
        for name in members:
            body = self.osim.bodies[name]
            r, p = self.default_pose[name]
            parts.append((body.mass, (p + r @ body.com - origin)[:2], float((r @ body.inertia_matrix @ r.T)[2, 2])))
        mass = sum(m for m, _, _ in parts)
        com = sum(m * c for m, c, _ in parts) / mass if mass > 0 else np.zeros(2)
        izz = sum(i + m * float(np.sum((c - com) ** 2)) for m, c, i in parts)
        return float(mass), float(izz), np.asarray(com, float)

    def _axis_tilts(self) -> dict[str, float]:
        """Tilt of each coordinate's motion from the plane: the child body's angular velocity
        (rotational) or origin velocity (translational) per unit rate, in the default pose."""
        kin, step = self.kinematics, 1e-6
        out = {}
        for k, name in enumerate(self.coordinates):
            child = self.osim.joints[self.osim.coordinates[name].joint].child.body
            moved = []
            for sign in (1.0, -1.0):
                c = np.array(kin.default)
                c[k] += sign * step
                moved.append(kin.transforms(c)[child])
            r = self.default_pose[child][0]
            omega = (moved[0][0] - moved[1][0]) / (2 * step) @ r.T
            w = np.array([omega[2, 1], omega[0, 2], omega[1, 0]])
            v = (moved[0][1] - moved[1][1]) / (2 * step)
            if self.osim.coordinates[name].motion_type == ROTATIONAL or np.linalg.norm(w) > 1e-9:
                n = np.linalg.norm(w)
                tilt = math.degrees(math.acos(min(1.0, abs(w[2]) / n))) if n > 0 else 90.0
            else:
                n = np.linalg.norm(v)
                tilt = math.degrees(math.asin(min(1.0, abs(v[2]) / n))) if n > 0 else 90.0
            out[name] = tilt
        return out

    # kinematics --------------------------------------------------------------------------------
    def pose(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(g (..., njoint, 3), q (..., nbody, 3)) for coordinates c (..., ncoord): the driven
        joint quantities [x m, y m, angle rad] and the planar body coordinates."""
        g, q, _ = self._planar(self.kinematics.transforms(c), np.shape(c)[:-1], range(len(self.bodies)), {})
        return g, q

    def _planar(self, transforms: dict, batch: tuple, rows: Sequence[int], known: dict) -> tuple[np.ndarray, np.ndarray, dict]:
        """(g (..., len(rows), 3), q (..., len(rows), 3), {body: phi (...,)}) of the planar bodies
        `rows` (parents first) from OpenSim body `transforms` (`ModelKinematics.transforms`);
        the angle of a parent outside `rows` comes from `known` {body: phi (...,)}, which is
        not changed."""
        phi = {"ground": np.zeros(batch)} | known
        g, q = [], []
        for j in rows:
            body = self.bodies[j]
            (r, p), (rp, pp) = transforms[body.name], transforms[body.parent]
            # cos, sin of the body's turn from the default pose (R R_default^T) relative to its parent's: the
            # turned x axis in the parent's turned frame
            x_axis = r @ self.default_pose[body.name][0][0]
            cos_sin = np.einsum("...ij,...i->...j", rp @ self.default_pose[body.parent][0][:2].T, x_axis)
            angle = np.arctan2(cos_sin[..., 1], cos_sin[..., 0])
            phi[body.name] = phi[body.parent] + angle
            offset = rotate(-phi[body.parent], p[..., :2] - pp[..., :2])
            g.append(np.concatenate([offset, angle[..., None]], axis=-1))
            centre = p[..., :2] + rotate(phi[body.name], np.broadcast_to(body.com, batch + (2,)))
            q.append(np.concatenate([centre, phi[body.name][..., None]], axis=-1))
        return np.stack(g, axis=-2), np.stack(q, axis=-2), phi

    def states(self, spline: Callable[[np.ndarray], np.ndarray], times: npt.ArrayLike) -> tuple[PlanarStates, np.ndarray]:
        """(`PlanarStates`, d g / d c (n, njoint, 3, len(in_plane))) along the coordinate trajectory
        `spline` (a callable t (n,) -> c (n, ncoord), such as `jaxmbd.datasets.natural_spline`)
        at `times` (n,) s.

        Rates and accelerations are fourth-order central differences in time over +-2 `TIME_STEP`
        (a quintic coordinate spline keeps them within about 1e-8 of the exact chain rule),
        the Jacobian central differences over +-`COORDINATE_STEP` in each in-plane coordinate.
        """
        return self.states_of_trials([spline], [times])[0]

    def states_of_trials(
        self, splines: Sequence[Callable[[np.ndarray], np.ndarray]], times: Sequence[npt.ArrayLike]
    ) -> list[tuple[PlanarStates, np.ndarray]]:
        """`states` of many trials of this model (`splines[i]` at `times[i]`) in one forward-kinematics pass."""
        h = TIME_STEP
        t = [np.asarray(ti, dtype=float) for ti in times]
        moved = [spline((ti[None, :] + h * np.arange(-2, 3)[:, None]).reshape(-1)).reshape(5, ti.size, -1) for spline, ti in zip(splines, t)]
        g, q = self.pose(np.concatenate(moved, axis=1))
        jacobian = self.joint_jacobian(np.concatenate([spline(ti) for spline, ti in zip(splines, t)]))
        first = lambda x: (x[0] - 8 * x[1] + 8 * x[3] - x[4]) / (12 * h)
        second = lambda x: (-x[0] + 16 * x[1] - 30 * x[2] + 16 * x[3] - x[4]) / (12 * h * h)
        out, start = [], 0
        for ti in t:
            rows = slice(start, start + ti.size)
            gi, qi = g[:, rows], q[:, rows]
            out.append((PlanarStates(qi[2], first(qi), second(qi), gi[2], first(gi), second(gi)), jacobian[rows]))
            start += ti.size
        return out

    def joint_jacobian(self, c: np.ndarray, coordinates: Sequence[str] | None = None) -> np.ndarray:
        """d g / d c (n, njoint, 3, len(coordinates)) at coordinates c (n, ncoord) by central
        differences, for the named `coordinates` (default `in_plane`). Moving a coordinate
        recomputes only its own joints' transforms and the poses of the bodies below them; no
        other joint's g depends on it."""
        c = np.asarray(c, dtype=float)
        kin, names = self.kinematics, self.in_plane if coordinates is None else tuple(coordinates)
        relative = kin.relative_transforms(c)
        base = kin.compose(relative)
        phi = self._planar(base, c.shape[:-1], range(len(self.bodies)), {})[2]
        out = np.zeros(c.shape[:1] + (len(self.bodies), 3, len(names)))
        for column, name in enumerate(names):
            k = self.coordinates.index(name)
            moved = kin.moved_by(k)
            rows = [j for j, body in enumerate(self.bodies) if body.name in moved]
            if not rows:
                continue
            shifted = c + np.array([COORDINATE_STEP, -COORDINATE_STEP])[:, None, None] * np.eye(c.shape[1])[k]  # (2, n, ncoord)
            transforms = kin.compose(relative | kin.relative_transforms(shifted, kin.driven_by(k)), base, moved)
            g = self._planar(transforms, shifted.shape[:-1], rows, phi)[0]  # the moved rows' angles are computed anew
            out[..., column][:, rows] = (g[0] - g[1]) / (2 * COORDINATE_STEP)
        return out

    # the engine model --------------------------------------------------------------------------
    def driver_names(self, body: PlanarBody) -> tuple[str, str, str]:
        """Names of the three drivers of `body`'s joint: x, y and angle."""
        return (f"{body.joint}.x", f"{body.joint}.y", f"{body.joint}.angle")

    def build(
        self,
        functions: Sequence[Sequence[AbstractFunction]],
        q0: npt.ArrayLike,
        loads: Sequence[tuple[str, dict[str, Any]]] = (),
        gravity: npt.ArrayLike | None = None,
        massless_floor: float = 0.0,
    ) -> Model:
        """The engine model driven by `functions` (njoint, 3) of time (x, y, angle per joint,
        e.g. `jaxmbd.Spline`s through `PlanarStates.g`), starting at `q0` (nbody, 3).

        `loads`: (body, dict of `ModelBuilder.applied_load` keywords) with global points, applied
        to the planar body holding that OpenSim body. `gravity` (2,) defaults to the model's.
        Bodies without mass or inertia get `massless_floor` kg and kg m^2 (the engine needs
        positive values; inverse dynamics is unchanged to that order).
        """
        g = self.osim.gravity[:2] if gravity is None else np.asarray(gravity, float)
        mb = ModelBuilder(gravity=tuple(float(x) for x in g))
        for body, q in zip(self.bodies, np.asarray(q0)):
            mb.body(body.name, max(body.mass, massless_floor), max(body.izz, massless_floor), q)
        for body, fns in zip(self.bodies, functions):
            parent_point = (0.0, 0.0) if body.parent == "ground" else -self.bodies[self._index[body.parent]].com
            points = (np.asarray(parent_point, float), -np.asarray(body.com))
            nx, ny, na = self.driver_names(body)
            mb.relative_coordinate_driver((body.parent, body.name), "x", fns[0], points=points, name=nx)
            mb.relative_coordinate_driver((body.parent, body.name), "y", fns[1], points=points, name=ny)
            mb.relative_angle_driver((body.name, body.parent), fns[2], name=na)
        for k, (osim_body, load) in enumerate(loads):
            mb.applied_load(self.root_of[osim_body], point_frame="global", name=f"load{k + 1}_{osim_body}", **load)
        return mb.build()

    def generalized_forces(self, driver_reactions: npt.ArrayLike, driver_names: Sequence[str], jacobian: np.ndarray) -> np.ndarray:
        """Q (n, ncolumn): the generalized force, N m or N, of each coordinate that the Jacobian
        d g / d c (n, njoint, 3, ncolumn) of `states` holds (`in_plane`), from the engine's
        driver reactions (n, ndriver) named `driver_names`."""
        where = {name: k for k, name in enumerate(driver_names)}
        r = np.stack([np.asarray(driver_reactions)[:, [where[n] for n in self.driver_names(b)]] for b in self.bodies], axis=1)
        return np.einsum("njk,njkc->nc", r, jacobian)
