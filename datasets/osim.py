"""OpenSim model files (``.osim``) of the 2.x, 3.x and 4.x XML layouts, read into frozen records.

What is read is what multibody kinematics and inverse dynamics need: bodies (mass, centre of
mass, inertia in the body frame), joints (parent and child frames, coordinates, and the spatial
transform of every joint type as six transform axes), coordinates (motion type as OpenSim 4
derives it, default value, range, locked) and coordinate couplers. Muscles, markers, wrapping and
geometry are not read; the names of the model's force elements are kept so that callers can say
what they leave out.

Layouts: OpenSim 4 (``OpenSimDocument Version`` 40000 and later) lists joints in
``JointSet`` with ``PhysicalOffsetFrame`` joint frames named by sockets; OpenSim 2.x/3.x
(versions 20xxx/30xxx) nest each joint inside its child ``Body`` (``parent_body``,
``location_in_parent``, ``orientation_in_parent``, ``location``, ``orientation``) and wrap
transform-axis functions in a ``<function>`` element. Anything that cannot be read exactly is
refused with a `DataFormatError` naming the file, the line and the element path.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
from types import MappingProxyType
from collections.abc import Mapping

import numpy as np

from jaxmbd import PHYSICAL_BOUNDS

from ._xml import element_path, parent_map, parse_xml
from .errors import DataFormatError
from .osim_functions import evaluate

ROTATIONAL, TRANSLATIONAL, COUPLED = "rotational", "translational", "coupled"

FUNCTION_KINDS = (
    "Constant", "LinearFunction", "SimmSpline", "NaturalCubicSpline", "PiecewiseLinearFunction",
    "PiecewiseConstantFunction", "PolynomialFunction", "MultiplierFunction", "Sine",
)  # fmt: skip
JOINT_TYPES = (
    "CustomJoint", "PinJoint", "SliderJoint", "WeldJoint", "PlanarJoint", "UniversalJoint", "GimbalJoint",
    "BallJoint", "FreeJoint",
)  # fmt: skip
#: Largest mass (kg) and moment of inertia (kg m^2) of one body that the reader accepts: a value
#: beyond these is a typing or unit error (1e308), not a segment.
MAX_BODY_MASS = 1.0e4
MAX_BODY_INERTIA = 1.0e4
#: Smallest mass (kg) and principal moment of inertia (kg m^2): the engine's lower bounds
#: (`jaxmbd.PHYSICAL_BOUNDS`), reached rather than exceeded, because an OpenSim model may hold
#: massless bodies (frames), which a planar model lumps into their neighbours.
MIN_BODY_MASS = PHYSICAL_BOUNDS["mass"].lower
MIN_BODY_INERTIA = PHYSICAL_BOUNDS["inertia"].lower
#: Largest magnitude of any number the reader takes from the file (an overflow beyond it).
MAX_MAGNITUDE = 1.0e6
_FORCE_TAG = re.compile(r"(Force|Muscle|Actuator|Ligament|Spring|Damper|Bushing)$")
_UNSUPPORTED_JOINTS = ("EllipsoidJoint", "ScapulothoracicJoint", "ConstantCurvatureJoint", "ZeroJoint")


@dataclasses.dataclass(frozen=True, eq=False)
class OsimFunction:
    """A function of one coordinate as written in the file.

    ``kind`` is the OpenSim element name (``NaturalCubicSpline`` is kept as written; OpenSim 4
    reads it as a ``SimmSpline``); ``values`` holds its numbers: ``value`` (Constant),
    ``coefficients`` (LinearFunction: slope, intercept; PolynomialFunction: highest power
    first), ``x`` and ``y`` knots (splines, piecewise functions), ``amplitude``/``omega``/``phase``/``offset`` (Sine), ``scale`` (MultiplierFunction, whose
    ``inner`` is the scaled function). ``path`` locates the element for error messages.
    """

    kind: str
    values: Mapping[str, np.ndarray | float]
    path: str
    inner: OsimFunction | None = None

    @property
    def is_linear(self) -> bool:
        """A LinearFunction, or a MultiplierFunction of one (OpenSim's test for motion types)."""
        if self.kind == "MultiplierFunction":
            return self.inner is not None and self.inner.is_linear
        return self.kind == "LinearFunction"


@dataclasses.dataclass(frozen=True, eq=False)
class OsimTransformAxis:
    """One of a joint's six transform axes: ``name`` rotation1..3 or translation1..3, the unit
    ``axis`` (3,) in the joint's parent frame convention, the ``coordinates`` it depends on and
    ``function`` of them (None: the axis does nothing)."""

    name: str
    axis: np.ndarray
    coordinates: tuple[str, ...]
    function: OsimFunction | None

    @property
    def is_rotation(self) -> bool:
        return self.name.startswith("rotation")


@dataclasses.dataclass(frozen=True, eq=False)
class OsimFrame:
    """A joint frame fixed in ``body``: origin ``translation`` (3,) m and body-fixed X-Y-Z Euler
    ``orientation`` (3,) rad, both in the body frame."""

    body: str
    translation: np.ndarray
    orientation: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class OsimCoordinate:
    """``motion_type`` rotational (rad), translational (m) or coupled (OpenSim 4's rule: the
    coordinate's first rotation axis, else its first translation axis, has a linear function)."""

    name: str
    joint: str
    motion_type: str
    default_value: float
    range: tuple[float, float]
    locked: bool


@dataclasses.dataclass(frozen=True, eq=False)
class OsimJoint:
    """A joint: ``parent`` and ``child`` frames, ``coordinates`` in file order and the six
    ``axes`` of its spatial transform (rotations body-fixed in order, then translations in the
    parent frame); every joint type is given in this form. ``reverse`` (2.x/3.x) swaps the roles
    of the two frames. ``path`` and ``line`` locate it in the file."""

    name: str
    type: str
    parent: OsimFrame
    child: OsimFrame
    coordinates: tuple[str, ...]
    axes: tuple[OsimTransformAxis, ...]
    reverse: bool
    path: str
    line: int | None

    def translation(self, value) -> np.ndarray:
        """Translation (3,) of the child frame in the parent frame at coordinate `value` of a
        one-coordinate joint (a moving knee centre); zero for joints without translations."""
        out = np.zeros(3)
        for axis in self.axes:
            if not axis.is_rotation and axis.function is not None:
                out = out + axis.axis * float(evaluate(axis.function, value if axis.coordinates else 0.0))
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class OsimBody:
    """mass kg, ``com`` (3,) m in the body frame, ``inertia`` (6,) kg m^2 [Ixx Iyy Izz Ixy Ixz
    Iyz] about the centre of mass in the body frame."""

    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    path: str
    line: int | None

    @property
    def izz(self) -> float:
        """The moment of inertia about the body's z axis (the sagittal one in gait models)."""
        return float(self.inertia[2])

    @property
    def inertia_matrix(self) -> np.ndarray:
        xx, yy, zz, xy, xz, yz = self.inertia
        return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


@dataclasses.dataclass(frozen=True, eq=False)
class OsimCoupler:
    """A CoordinateCouplerConstraint: ``dependent`` = ``scale`` * ``function``(independent)."""

    name: str
    dependent: str
    independent: tuple[str, ...]
    function: OsimFunction
    scale: float


@dataclasses.dataclass(frozen=True, eq=False)
class OsimModel:
    """An OpenSim model: ``bodies``, ``joints`` (by child body: each body has one joint to its
    parent), ``coordinates`` in file order, ``couplers``, ``gravity`` (3,) m/s^2, ``forces``
    ((type, name) of each force element), ``version`` (``OpenSimDocument Version``) and
    ``source`` (the file)."""

    name: str
    version: int
    gravity: np.ndarray
    bodies: Mapping[str, OsimBody]
    joints: Mapping[str, OsimJoint]
    coordinates: Mapping[str, OsimCoordinate]
    couplers: tuple[OsimCoupler, ...]
    forces: tuple[tuple[str, str], ...]
    component_forces: tuple[tuple[str, str], ...]
    source: str

    @property
    def total_mass(self) -> float:
        return float(sum(b.mass for b in self.bodies.values()))

    def joint_of(self, body: str) -> OsimJoint:
        """The joint whose child is `body`."""
        for j in self.joints.values():
            if j.child.body == body:
                return j
        raise KeyError(f"{self.source}: no joint has child body {body!r}")

    def children(self, body: str) -> list[OsimJoint]:
        """Joints whose parent is `body`, in file order."""
        return [j for j in self.joints.values() if j.parent.body == body]


class _Document:
    """The parsed file with helpers that raise `DataFormatError` at an element."""

    def __init__(self, path):
        self.source, self.root, self.lines = parse_xml(path)
        self.parents = parent_map(self.root)

    def line(self, el) -> int | None:
        return self.lines.get(id(el))

    def path(self, el) -> str:
        return element_path(el, self.parents)

    def error(self, el, reason: str):
        return DataFormatError(self.source, self.line(el), self.path(el), reason)

    def numbers(self, el, tag: str, n: int | None, default=None) -> np.ndarray:
        child = el.find(tag)
        text = None if child is None else (child.text or "")
        if text is None and default is not None:
            return np.asarray(default, dtype=float)
        if text is None:
            raise self.error(el, f"missing <{tag}>")
        if not text.strip():
            raise self.error(child, f"<{tag}> is empty; it needs {n or 'some'} number{'s' if n != 1 else ''}")
        try:
            values = np.asarray([float(v) for v in text.split()], dtype=float)
        except ValueError:
            raise self.error(child, f"<{tag}> {text.strip()[:60]!r} is not a list of numbers") from None
        if n is not None and values.shape != (n,):
            raise self.error(child, f"<{tag}> needs {n} numbers, got {values.size}")
        if not np.all(np.isfinite(values)):
            raise self.error(child, f"<{tag}> has a value that is not finite: {text.strip()[:60]!r}")
        if np.any(np.abs(values) > MAX_MAGNITUDE):
            raise self.error(child, f"<{tag}> has a value beyond +-{MAX_MAGNITUDE:g}, no length, angle or mass of a model: {text.strip()[:60]!r}")
        return values

    def number(self, el, tag: str, default: float | None = None) -> float:
        return float(self.numbers(el, tag, 1, None if default is None else [default])[0])

    def text(self, el, tag: str, default: str = "") -> str:
        child = el.find(tag)
        return default if child is None or child.text is None else child.text.strip()


def _function(doc: _Document, element) -> OsimFunction | None:
    """The function held by `element` (directly, or wrapped in ``<function>``); None if none."""
    for child in element:
        tag = child.tag
        if tag == "function" or tag == "coupled_coordinates_function":
            inner = _function(doc, child)
            if inner is not None:
                return inner
            continue
        if tag in FUNCTION_KINDS:
            return _parse_function(doc, child)
        if tag.endswith("Function") or tag.endswith("Spline") or tag in ("Constant", "StepFunction"):
            raise doc.error(child, f"unsupported function <{tag}>; jaxmbd reads {', '.join(FUNCTION_KINDS)}")
    return None


def _parse_function(doc: _Document, el) -> OsimFunction:
    tag, path = el.tag, doc.path(el)
    if tag == "Constant":
        return OsimFunction(tag, MappingProxyType({"value": doc.number(el, "value")}), path)
    if tag == "LinearFunction":
        return OsimFunction(tag, MappingProxyType({"coefficients": doc.numbers(el, "coefficients", 2)}), path)
    if tag == "PolynomialFunction":
        return OsimFunction(tag, MappingProxyType({"coefficients": doc.numbers(el, "coefficients", None)}), path)
    if tag == "Sine":
        values = {k: doc.number(el, k, d) for k, d in (("amplitude", 1.0), ("omega", 1.0), ("phase", 0.0), ("offset", 0.0))}
        return OsimFunction(tag, MappingProxyType(values), path)
    if tag == "MultiplierFunction":
        inner = _function(doc, el)
        if inner is None:
            raise doc.error(el, "MultiplierFunction without a function")
        return OsimFunction(tag, MappingProxyType({"scale": doc.number(el, "scale", 1.0)}), path, inner)
    x, y = doc.numbers(el, "x", None), doc.numbers(el, "y", None)
    least = 1 if tag == "PiecewiseConstantFunction" else 2
    if x.size != y.size or x.size < least:
        raise doc.error(el, f"<{tag}> needs as many <x> as <y> values, at least {least} (got {x.size} and {y.size})")
    if np.any(np.diff(x) <= 0):
        raise doc.error(el, f"<{tag}> <x> values must increase")
    return OsimFunction(tag, MappingProxyType({"x": x, "y": y}), path)


def _motion_type(name: str, axes: tuple[OsimTransformAxis, ...]) -> str:
    using = [a for a in axes if name in a.coordinates]
    for wanted, kind in ((True, ROTATIONAL), (False, TRANSLATIONAL)):
        first = next((a for a in using if a.is_rotation == wanted), None)
        if first is not None:
            return kind if first.function is not None and first.function.is_linear else COUPLED
    return ROTATIONAL


def _unit(v) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return np.asarray(v, dtype=float) / n if n > 0 else np.zeros(3)


_IDENTITY = MappingProxyType({"coefficients": np.array([1.0, 0.0])})
_STANDARD_AXES = {  # joint type -> ((axis name, unit axis, coordinate index), ...)
    "PinJoint": (("rotation1", (0, 0, 1), 0),),
    "SliderJoint": (("translation1", (1, 0, 0), 0),),
    "WeldJoint": (),
    "PlanarJoint": (("rotation1", (0, 0, 1), 0), ("translation1", (1, 0, 0), 1), ("translation2", (0, 1, 0), 2)),
    "UniversalJoint": (("rotation1", (1, 0, 0), 0), ("rotation2", (0, 1, 0), 1)),
    "GimbalJoint": (("rotation1", (1, 0, 0), 0), ("rotation2", (0, 1, 0), 1), ("rotation3", (0, 0, 1), 2)),
    "BallJoint": (("rotation1", (1, 0, 0), 0), ("rotation2", (0, 1, 0), 1), ("rotation3", (0, 0, 1), 2)),
    "FreeJoint": (
        ("rotation1", (1, 0, 0), 0), ("rotation2", (0, 1, 0), 1), ("rotation3", (0, 0, 1), 2),
        ("translation1", (1, 0, 0), 3), ("translation2", (0, 1, 0), 4), ("translation3", (0, 0, 1), 5),
    ),
}  # fmt: skip


def _axes(doc: _Document, el, coordinates: tuple[str, ...]) -> tuple[OsimTransformAxis, ...]:
    if el.tag == "CustomJoint":
        st = el.find("SpatialTransform")
        if st is None:
            raise doc.error(el, "CustomJoint without a <SpatialTransform>")
        axes = []
        for ta in st.findall("TransformAxis"):
            name = ta.get("name", "")
            if not re.fullmatch(r"(rotation|translation)[123]", name):
                raise doc.error(ta, f"TransformAxis name {name!r} is not rotation1..3 or translation1..3")
            coords = tuple(doc.text(ta, "coordinates").split())
            for c in coords:
                if c not in coordinates:
                    raise doc.error(ta, f"uses coordinate {c!r}, which joint {el.get('name')!r} does not define")
            if len(coords) > 1:
                raise doc.error(ta, f"a function of {len(coords)} coordinates ({', '.join(coords)}) is not supported")
            function = _function(doc, ta)
            if function is None and coords:
                function = OsimFunction("LinearFunction", _IDENTITY, doc.path(ta))
            axes.append(OsimTransformAxis(name, _unit(doc.numbers(ta, "axis", 3)), coords, function))
        return tuple(sorted(axes, key=lambda a: (not a.is_rotation, a.name)))
    spec = _STANDARD_AXES[el.tag]
    if len(coordinates) != len(spec):
        raise doc.error(el, f"a {el.tag} has {len(spec)} coordinates, this one {len(coordinates)}")
    path = doc.path(el)
    return tuple(
        OsimTransformAxis(name, np.asarray(axis, float), (coordinates[k],), OsimFunction("LinearFunction", _IDENTITY, path))
        for name, axis, k in spec
    )


def _coordinate_elements(el) -> list:
    block = el.find("coordinates")
    if block is None:
        block = el.find("CoordinateSet/objects")
    return [] if block is None else block.findall("Coordinate")


def _coordinates(doc: _Document, el, joint: str, axes) -> list[OsimCoordinate]:
    out = []
    for c in _coordinate_elements(el):
        name = c.get("name")
        if not name:
            raise doc.error(c, "Coordinate without a name")
        rng = doc.numbers(c, "range", 2, default=[-math.inf, math.inf])
        out.append(OsimCoordinate(
            name, joint, _motion_type(name, axes), doc.number(c, "default_value", 0.0), (float(rng[0]), float(rng[1])),
            doc.text(c, "locked", "false").lower() == "true",
        ))  # fmt: skip
    return out


def _socket_name(text: str) -> str:
    """Last component of a socket path ('/bodyset/femur_r', '../femur_r', 'femur_r_offset')."""
    return text.strip().rstrip("/").split("/")[-1]


def _socket(doc: _Document, el, *tags) -> str:
    for tag in tags:
        value = doc.text(el, tag)
        if value:
            return value
    raise doc.error(el, f"missing <{tags[0]}>")


def _joint_v4(doc: _Document, el, bodies) -> tuple[OsimJoint, list[OsimCoordinate]]:
    frames = {}
    for f in el.findall("frames/PhysicalOffsetFrame"):
        body = _socket_name(_socket(doc, f, "socket_parent", "socket_parent_connectee_name"))
        frames[f.get("name")] = (f, OsimFrame(body, doc.numbers(f, "translation", 3, [0, 0, 0]), doc.numbers(f, "orientation", 3, [0, 0, 0])))

    def resolve(tags) -> OsimFrame:
        name = _socket_name(_socket(doc, el, *tags))
        if name in frames:
            frame = frames[name][1]
        else:
            frame = OsimFrame(name, np.zeros(3), np.zeros(3))
        if frame.body != "ground" and frame.body not in bodies:
            raise doc.error(el, f"frame {name!r} is not a body, a ground or one of the joint's own frames")
        return frame

    parent = resolve(("socket_parent_frame", "socket_parent_frame_connectee_name"))
    child = resolve(("socket_child_frame", "socket_child_frame_connectee_name"))
    coord_names = tuple(c.get("name") for c in _coordinate_elements(el))
    axes = _axes(doc, el, coord_names)
    joint = OsimJoint(el.get("name"), el.tag, parent, child, coord_names, axes, False, doc.path(el), doc.line(el))
    return joint, _coordinates(doc, el, joint.name, axes)


def _joint_v3(doc: _Document, el, child: str) -> tuple[OsimJoint, list[OsimCoordinate]]:
    parent = OsimFrame(
        _socket_name(_socket(doc, el, "parent_body")),
        doc.numbers(el, "location_in_parent", 3, [0, 0, 0]), doc.numbers(el, "orientation_in_parent", 3, [0, 0, 0]),
    )  # fmt: skip
    frame = OsimFrame(child, doc.numbers(el, "location", 3, [0, 0, 0]), doc.numbers(el, "orientation", 3, [0, 0, 0]))
    coord_names = tuple(c.get("name") for c in _coordinate_elements(el))
    axes = _axes(doc, el, coord_names)
    reverse = doc.text(el, "reverse", "false").lower() == "true"
    joint = OsimJoint(el.get("name"), el.tag, parent, frame, coord_names, axes, reverse, doc.path(el), doc.line(el))
    return joint, _coordinates(doc, el, joint.name, axes)


def _body(doc: _Document, b) -> OsimBody:
    name = b.get("name")
    mass = doc.number(b, "mass", 0.0)
    if not MIN_BODY_MASS <= mass <= MAX_BODY_MASS:
        raise doc.error(b, f"body {name!r}: mass {mass:g} kg is {'negative' if mass < MIN_BODY_MASS else 'beyond any body segment'}")
    com = doc.numbers(b, "mass_center", 3, [0, 0, 0])
    if b.find("inertia") is not None:
        inertia = doc.numbers(b, "inertia", 6)
    else:  # 2.x/3.x
        inertia = np.asarray([doc.number(b, f"inertia_{k}", 0.0) for k in ("xx", "yy", "zz", "xy", "xz", "yz")])
    if np.any(inertia[:3] < MIN_BODY_INERTIA) or np.any(np.abs(inertia) > MAX_BODY_INERTIA):
        raise doc.error(b, f"body {name!r}: moments of inertia {inertia.tolist()} kg m^2 are negative or beyond any body segment")
    return OsimBody(name, mass, com, inertia, doc.path(b), doc.line(b))


def _couplers(doc: _Document, model_el, coordinates) -> tuple[OsimCoupler, ...]:
    out = []
    for c in model_el.iter("CoordinateCouplerConstraint"):
        if doc.text(c, "isDisabled", "false").lower() == "true" or doc.text(c, "isEnforced", "true").lower() == "false":
            continue
        dependent = doc.text(c, "dependent_coordinate_name")
        independent = tuple(doc.text(c, "independent_coordinate_names").split())
        for name in (dependent, *independent):
            if name not in coordinates:
                raise doc.error(c, f"names coordinate {name!r}, which the model does not have")
        if len(independent) != 1:
            raise doc.error(c, f"a coupler of {len(independent)} independent coordinates is not supported")
        function = _function(doc, c)
        if function is None:
            raise doc.error(c, "CoordinateCouplerConstraint without a coupled_coordinates_function")
        out.append(OsimCoupler(c.get("name", ""), dependent, independent, function, doc.number(c, "scale_factor", 1.0)))
    return tuple(out)


def read_osim(path: str | os.PathLike[str]) -> OsimModel:
    """Read an OpenSim model file of any XML generation (2.x, 3.x, 4.x).

    **Returns:** an `OsimModel` whose joints are keyed by name and whose coordinates keep the
    file's order. **Raises:** `DataFormatError` (file, line, element path) for XML that does not
    parse, missing or non-numeric fields, negative masses or inertias, unknown bodies, joint
    types or functions that cannot be evaluated exactly, and non-SI length or force units.
    """
    doc = _Document(path)
    root = doc.root
    model_el = root if root.tag == "Model" else root.find("Model")
    if model_el is None:
        raise doc.error(root, "no <Model> element")
    version = int(root.get("Version", "40000") or 40000) if root.tag == "OpenSimDocument" else 40000
    for tag, unit in (("length_units", "meters"), ("force_units", "N")):
        value = doc.text(model_el, tag, unit)
        if value.lower() not in (unit.lower(), "m", "newtons"):
            raise doc.error(model_el, f"<{tag}> is {value!r}; only SI units ({unit}) are read")
    gravity = doc.numbers(model_el, "gravity", 3, [0, -9.80665, 0])
    body_els = [b for b in model_el.findall("BodySet/objects/Body") if b.get("name") != "ground"]
    bodies = {}
    for b in body_els:
        body = _body(doc, b)
        if body.name in bodies:
            raise doc.error(b, f"duplicate body name {body.name!r}")
        bodies[body.name] = body
    joints: dict[str, OsimJoint] = {}
    coordinates: dict[str, OsimCoordinate] = {}

    def add(joint, coords, el):
        if joint.name in joints:
            raise doc.error(el, f"duplicate joint name {joint.name!r}")
        for body in (joint.parent.body, joint.child.body):
            if body != "ground" and body not in bodies:
                raise doc.error(el, f"joint {joint.name!r} names body {body!r}, which the model does not have")
        joints[joint.name] = joint
        for c in coords:
            if c.name in coordinates:
                raise doc.error(el, f"duplicate coordinate name {c.name!r}")
            coordinates[c.name] = c

    def check_type(j):
        if j.tag in _UNSUPPORTED_JOINTS:
            raise doc.error(j, f"{j.tag} is not supported (jaxmbd reads {', '.join(JOINT_TYPES)})")

    if version >= 40000 or model_el.find("JointSet") is not None:
        for j in model_el.findall("JointSet/objects/*"):
            check_type(j)
            if j.tag in JOINT_TYPES:
                add(*_joint_v4(doc, j, bodies), j)
            else:
                raise doc.error(j, f"unknown joint type <{j.tag}>")
    for b in body_els:  # 2.x/3.x: the joint to the parent lives in the child body
        for j in b.findall("Joint/*"):
            check_type(j)
            if j.tag not in JOINT_TYPES:
                raise doc.error(j, f"unknown joint type <{j.tag}>")
            add(*_joint_v3(doc, j, b.get("name", "")), j)
    children = [j.child.body for j in joints.values()]
    for name in bodies:
        if children.count(name) != 1:
            what = "no joint" if name not in children else f"{children.count(name)} joints"
            raise doc.error(model_el, f"body {name!r} has {what} to a parent; every body needs exactly one")
    _check_tree(doc, model_el, joints)
    forces = tuple((f.tag, f.get("name", "")) for f in model_el.findall("ForceSet/objects/*"))
    component_forces = tuple((f.tag, f.get("name", "")) for f in model_el.findall("components/*") if _FORCE_TAG.search(f.tag))
    return OsimModel(
        model_el.get("name", ""), version, gravity, MappingProxyType(bodies), MappingProxyType(joints),
        MappingProxyType(coordinates), _couplers(doc, model_el, coordinates), forces, component_forces, doc.source,
    )  # fmt: skip


def _check_tree(doc: _Document, model_el, joints) -> None:
    parent_of = {j.child.body: j.parent.body for j in joints.values()}
    for body in parent_of:
        seen, node = {body}, body
        while node != "ground":
            node = parent_of[node]
            if node in seen:
                raise doc.error(model_el, f"the joints form a loop through body {body!r}")
            seen.add(node)
