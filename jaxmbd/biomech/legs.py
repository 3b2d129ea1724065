"""The legs of any OpenSim gait model, found by topology: the two chains of planar bodies from the
pelvis (the root) down to the two lowest bodies of the default pose. A leg's thigh is the first
body of its chain, the shank the second, the foot everything below; its side is where its hip
lies (OpenSim's z points right), else what the body names say.

`leg_segments` gives each segment's mass properties and joint points in the frame of its planar
body, with the origin moved to its proximal joint centre (`jaxmbd.biomech.gait7.Segment`);
`leg_motion` the hip centre, segment angles, knee flexion and ankle angle of a motion, in the
engine's convention (knee flexion = phi_thigh - phi_shank, positive in flexion whatever sign the
model's knee coordinate has).
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from .gait7 import Segment
from .sagittal import SagittalModel


@dataclasses.dataclass(frozen=True)
class Leg:
    """`side` "r" or "l"; `chain` planar body names from the thigh down; `thigh`, `shank`,
    `foot` their `Segment`s (the foot lumps every body below the shank in the default pose);
    `heel` and `toe` the OpenSim bodies whose origins stand for the heel and the toe."""

    side: str
    chain: tuple[str, ...]
    thigh: Segment
    shank: Segment
    foot: Segment
    heel: str
    toe: str


def leg_chains(sag: SagittalModel) -> list[tuple[str, ...]]:
    """The leg chains (planar body names, hip to toe; two, or one for a one-legged model), by the
    rule of the module docstring. **Raises:** ValueError for a model without a chain of at least
    three bodies below its root."""
    parent = {b.name: b.parent for b in sag.bodies}
    root = sag.bodies[0].name
    height = {b.name: float(sag.default_pose[b.name][1][1]) for b in sag.bodies}

    def chain(body):
        out = []
        while body not in ("ground", root):
            out.append(body)
            body = parent[body]
        return tuple(out[::-1])

    leaves = sorted((b.name for b in sag.bodies if b.name not in parent.values()), key=height.__getitem__)
    chains, starts = [], set()
    for leaf in leaves:
        c = chain(leaf)
        if len(c) >= 3 and c[0] not in starts:
            chains.append(c)
            starts.add(c[0])
        if len(chains) == 2:
            break
    if not chains:
        raise ValueError(f"{sag.osim.source}: no leg (a chain of thigh, shank and foot below {root!r}) in this model")
    return chains


def _side_by_name(names) -> str | None:
    """"r" or "l" from name tokens (`_r`, `r_`, `right`; `_l`, `l_`, `left`), None if they do not say."""
    text = " ".join(names).lower()
    right = len(re.findall(r"(?:^|[^a-z])r(?:_|$|\s)|_r\b|right", text))
    left = len(re.findall(r"(?:^|[^a-z])l(?:_|$|\s)|_l\b|left", text))
    return "r" if right > left else "l" if left > right else None


def _segment(sag: SagittalModel, owner: str, members, proximal: np.ndarray, distal: np.ndarray) -> Segment:
    """Lumped mass properties of OpenSim bodies `members` in the planar frame of `owner`, with
    the origin at `proximal` (ground, default pose) and the `distal` joint point."""
    mass, izz, com = sag.lumped(members, owner)
    origin = sag.default_pose[owner][1]
    base = (proximal - origin)[:2]
    return Segment(mass, izz, tuple(com - base), tuple((distal - origin)[:2] - base))


def joint_centre(sag: SagittalModel, body: str) -> np.ndarray:
    """Default-pose position (3,) in ground of the centre of the joint that carries `body`."""
    joint = sag.osim.joint_of(body)
    r, p = sag.default_pose[body]
    return p + r @ joint.child.translation


def legs(sag: SagittalModel) -> dict[str, Leg]:
    """{"r": Leg, "l": Leg} of an OpenSim gait model (one entry for a one-legged model).
    **Raises:** ValueError when there is no leg or the sides cannot be told apart."""
    chains = leg_chains(sag)
    hips = [float(joint_centre(sag, c[0])[2]) for c in chains]
    if len(chains) == 1 and abs(hips[0]) > 1e-6:
        sides = ["r" if hips[0] > 0 else "l"]
    elif len(chains) == 2 and abs(hips[0] - hips[1]) > 1e-6:
        sides = ["r", "l"] if hips[0] > hips[1] else ["l", "r"]
    else:
        named = [_side_by_name([m for name in c for m in sag.bodies[sag.names.index(name)].members]) for c in chains]
        if None in named or len(set(named)) != len(named):
            raise ValueError(f"{sag.osim.source}: the legs ({', '.join(repr(c[0]) for c in chains)}) have their hips at the "
                             "same z and their names do not say which is right")  # fmt: skip
        sides = [s for s in named if s is not None]
    out = {}
    for side, chain in zip(sides, chains):
        members = {name: sag.bodies[sag.names.index(name)].members for name in chain}
        foot_bodies = tuple(b for name in chain[2:] for b in members[name])
        toe = foot_bodies[-1]
        ends = [joint_centre(sag, chain[k]) for k in range(3)]
        toe_point = joint_centre(sag, toe) if len(foot_bodies) > 1 else sag.default_pose[toe][1]
        out[side] = Leg(
            side, chain,
            _segment(sag, chain[0], members[chain[0]], ends[0], ends[1]),
            _segment(sag, chain[1], members[chain[1]], ends[1], ends[2]),
            _segment(sag, chain[2], foot_bodies, ends[2], toe_point),
            heel=foot_bodies[1 if len(foot_bodies) > 1 else 0], toe=toe,
        )  # fmt: skip
    return out


def leg_motion(sag: SagittalModel, leg: Leg, c) -> dict[str, np.ndarray]:
    """Along coordinates c (n, ncoord): `hip` (n, 2) m the hip centre; `thigh_angle`,
    `shank_angle`, `foot_angle` (n,) rad of the planar frames; `knee` (n,) rad flexion;
    `ankle` (n,) rad (phi_foot - phi_shank); `heel`, `toe`, `pelvis` (n, 2) m origins."""
    _, q = sag.pose(c)
    transforms = sag.kinematics.transforms(c)
    angle = {name: q[:, sag.names.index(name), 2] for name in leg.chain[:3]}
    r, p = transforms[sag.osim.joint_of(leg.chain[0]).child.body]
    hip = p + np.einsum("nij,j->ni", r, sag.osim.joint_of(leg.chain[0]).child.translation)
    thigh, shank, foot = (angle[name] for name in leg.chain[:3])
    return {
        "hip": hip[:, :2], "thigh_angle": thigh, "shank_angle": shank, "foot_angle": foot,
        "knee": thigh - shank, "ankle": foot - shank, "heel": transforms[leg.heel][1][:, :2],
        "toe": transforms[leg.toe][1][:, :2], "pelvis": transforms[sag.bodies[0].name][1][:, :2],
    }  # fmt: skip
