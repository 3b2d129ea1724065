"""Forward kinematics of an OpenSim model (`jaxmbd.datasets.osim.OsimModel`), batched NumPy.

`ModelKinematics(osim).transforms(c)` gives every body's rotation (..., 3, 3) and origin
(..., 3) in the ground frame for coordinate values `c` (..., ncoord) (the model's coordinates in
file order, rad and m), exactly as OpenSim composes them: a joint places its parent frame in the
parent body (translation, then body-fixed X-Y-Z Euler orientation), applies its spatial
transform (the rotation axes in turn, each about the axis carried by the rotations before it,
then the translations along parent-frame axes) and reaches the child body through the inverse
of its child frame. Host-side and compile-free: a trial of thousands of samples takes
milliseconds (tests/biomechanics/test_opensim_model.py checks it against OpenSim 4.6).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from jaxmbd.datasets.errors import DataFormatError
from jaxmbd.datasets.osim import OsimJoint, OsimModel
from jaxmbd.datasets.osim_functions import evaluate


def _cross_matrix(axis) -> np.ndarray:
    n = np.asarray(axis, dtype=float)
    return np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])


def axis_rotation(axis, angle):
    """Rotation matrices (..., 3, 3) about the unit `axis` (3,) by angles (...,) rad (Rodrigues)."""
    k = _cross_matrix(axis)
    a = np.asarray(angle, dtype=float)[..., None, None]
    return np.eye(3) + np.sin(a) * k + (1.0 - np.cos(a)) * (k @ k)


def euler_xyz(angles) -> np.ndarray:
    """Body-fixed X-Y-Z rotation (3, 3) of OpenSim frame orientations (NumPy, constant)."""
    out = np.eye(3)
    for axis, a in zip(np.eye(3), np.asarray(angles, float)):
        k = _cross_matrix(axis)
        out = out @ (np.eye(3) + np.sin(a) * k + (1.0 - np.cos(a)) * (k @ k))
    return out


@dataclasses.dataclass(frozen=True)
class _Link:
    joint: OsimJoint
    parent: str
    child: str
    parent_rotation: np.ndarray  # joint frame F in the parent body
    parent_origin: np.ndarray
    child_rotation: np.ndarray  # joint frame M in the child body
    child_origin: np.ndarray
    axes: tuple  # (is_rotation, unit axis (3,), coordinate index or None, function)


def _is_zero(function) -> bool:
    """A function that is identically 0 (the unused axes of custom joints): nothing to apply."""
    if function is None:
        return True
    if function.kind == "MultiplierFunction":
        return function.values["scale"] == 0 or _is_zero(function.inner)
    return function.kind == "Constant" and function.values["value"] == 0


class ModelKinematics:
    """Body poses of an OpenSim model as functions of its coordinates.

    **Attributes:** `coordinates` (names, file order), `bodies` (non-ground body names from the
    root outward: parents before children), `default` (ncoord,) default coordinate values.
    **Raises:** `DataFormatError` for a reversed 2.x/3.x joint (not supported).
    """

    def __init__(self, osim: OsimModel):
        self.osim = osim
        self.coordinates = tuple(osim.coordinates)
        self.default = np.asarray([c.default_value for c in osim.coordinates.values()], float)
        index = {c: k for k, c in enumerate(self.coordinates)}
        links, placed = [], {"ground"}
        pending = list(osim.joints.values())
        while pending:
            ready = [j for j in pending if j.parent.body in placed]
            for j in ready:
                if j.reverse:
                    raise DataFormatError(osim.source, j.line, j.path, "reversed joints (<reverse>true</reverse>) are not supported")
                axes = tuple((a.is_rotation, a.axis, index[a.coordinates[0]] if a.coordinates else None, a.function) for a in j.axes
                             if not _is_zero(a.function))  # fmt: skip
                links.append(_Link(j, j.parent.body, j.child.body, euler_xyz(j.parent.orientation), j.parent.translation,
                                   euler_xyz(j.child.orientation), j.child.translation, axes))  # fmt: skip
                placed.add(j.child.body)
                pending.remove(j)
            if not ready:  # the reader refuses loops and orphans; this guards the invariant
                raise DataFormatError(osim.source, None, pending[0].path, "joint not connected to the ground")
        self._links = tuple(links)
        self.bodies = tuple(link.child for link in links)
        self.parent = {link.child: link.parent for link in links}
        self.joint = {link.child: link.joint for link in links}

    def joint_transform(self, link: _Link, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R (..., 3, 3), p (..., 3)) of the child body in the parent body frame."""
        batch = c.shape[:-1]
        rotation, translation = np.broadcast_to(np.eye(3), batch + (3, 3)), np.zeros(batch + (3,))
        for is_rotation, axis, k, function in link.axes:
            value = evaluate(function, c[..., k] if k is not None else np.zeros(batch))
            if is_rotation:
                rotation = rotation @ axis_rotation(axis, value)
            else:
                translation = translation + value[..., None] * axis
        r_mc = link.child_rotation
        r = link.parent_rotation @ rotation @ r_mc.T
        back = rotation @ (r_mc.T @ link.child_origin)
        p = link.parent_origin + (translation - back) @ link.parent_rotation.T
        return r, p

    def driven_by(self, k: int) -> tuple[str, ...]:
        """The child bodies of the joints with an axis driven by coordinate `k` (file order)."""
        return tuple(link.child for link in self._links if any(index == k for _, _, index, _ in link.axes))

    def moved_by(self, k: int) -> frozenset[str]:
        """The bodies whose pose depends on coordinate `k`: the subtrees of `driven_by(k)`."""
        moved, driven = set(), self.driven_by(k)
        for link in self._links:  # parents come first
            if link.parent in moved or link.child in driven:
                moved.add(link.child)
        return frozenset(moved)

    def relative_transforms(self, c: np.ndarray, children: Sequence[str] | None = None) -> dict[str, tuple]:
        """{child body: (R (..., 3, 3), p (..., 3))} of each joint (or of the joints of
        `children`) in its parent body for coordinates c (..., ncoord)."""
        c = np.asarray(c, dtype=float)
        return {link.child: self.joint_transform(link, c) for link in self._links if children is None or link.child in children}

    def compose(self, relative: dict[str, tuple], base: dict[str, tuple] | None = None, moved: frozenset[str] = frozenset()) -> dict[str, tuple]:
        """{body: (R (..., 3, 3), origin (..., 3))} in the ground frame from the joints'
        `relative_transforms`. With `base` (an earlier `compose`), only the bodies in `moved`
        are composed; the others are `base`'s entries (all shapes broadcast)."""
        out = {"ground": (np.eye(3), np.zeros(3))}
        for link in self._links:
            if base is not None and link.child not in moved:
                out[link.child] = base[link.child]
                continue
            (rp, pp), (r, p) = out[link.parent], relative[link.child]
            out[link.child] = (rp @ r, pp + np.einsum("...ij,...j->...i", rp, p))
        return out

    def transforms(self, c: np.ndarray) -> dict[str, tuple]:
        """{body: (R (..., 3, 3), origin (..., 3))} in the ground frame for coordinates c
        (..., ncoord)."""
        c = np.asarray(c, dtype=float)
        batch = c.shape[:-1]
        out = self.compose(self.relative_transforms(c))
        out["ground"] = (np.broadcast_to(np.eye(3), batch + (3, 3)), np.zeros(batch + (3,)))
        return out
