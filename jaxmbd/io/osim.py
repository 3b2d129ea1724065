"""Read the bodies and joints of an OpenSim model file (.osim) for planar (sagittal) models.

Only what a planar model needs is read: each body's mass, centre of mass and inertia (body
frame), and each joint's parent and child bodies, the joint frames' offsets in those bodies,
its coordinates and (for a `CustomJoint`) its transform axes with their functions of the
coordinates (`LinearFunction`, `Constant`, `SimmSpline`, `MultiplierFunction`). Both the OpenSim
4 layout (joints in a `JointSet`, frames as `PhysicalOffsetFrame`s) and the OpenSim 3 layout
(a joint inside its child `Body`, with `location_in_parent` and `location`) are understood.

OpenSim's sagittal plane is x (forward) - y (up); rotations in that plane are about z, so the
planar moment of inertia is `Izz` and the planar angles are rotations about z.
"""

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np


def _floats(text, n=None, what="value"):
    values = np.asarray([float(v) for v in (text or "").split()], dtype=float)
    if n is not None and values.shape != (n,):
        raise ValueError(f"{what}: expected {n} numbers, got {values.tolist()}")
    return values


def _text(element, tag, default=None):
    child = element.find(tag)
    if child is None or child.text is None:
        return default
    return child.text.strip()


@dataclasses.dataclass(frozen=True)
class OsimFunction:
    """A function of one coordinate: kind "linear" (slope, intercept), "constant" (value) or
    "spline" (x, y knots; evaluated as a not-a-knot cubic, which matches OpenSim's SimmSpline
    closely inside the knot range), times `scale` (a `MultiplierFunction`)."""

    kind: str
    params: tuple
    scale: float = 1.0

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        if self.kind == "constant":
            out = np.full_like(x, self.params[0])
        elif self.kind == "linear":
            out = self.params[0] * x + self.params[1]
        elif self.kind == "spline":
            from scipy.interpolate import CubicSpline

            out = CubicSpline(np.asarray(self.params[0]), np.asarray(self.params[1]), bc_type="not-a-knot")(x)
        else:  # pragma: no cover - rejected when parsed
            raise ValueError(self.kind)
        return self.scale * out


def _function(element):
    """Parse the first function element under `element`; None if there is none."""
    for child in element:
        tag = child.tag
        if tag == "LinearFunction":
            c = _floats(_text(child, "coefficients"), 2, "LinearFunction coefficients")
            return OsimFunction("linear", (float(c[0]), float(c[1])))
        if tag == "Constant":
            return OsimFunction("constant", (float(_text(child, "value", "0")),))
        if tag in ("SimmSpline", "NaturalCubicSpline", "GCVSpline"):
            x = tuple(_floats(_text(child, "x")))
            y = tuple(_floats(_text(child, "y")))
            return OsimFunction("spline", (x, y))
        if tag == "MultiplierFunction":
            inner = _function(child.find("function")) if child.find("function") is not None else None
            scale = float(_text(child, "scale", "1"))
            if inner is None:
                return OsimFunction("constant", (0.0,), scale)
            return dataclasses.replace(inner, scale=inner.scale * scale)
    return None


@dataclasses.dataclass(frozen=True)
class OsimBody:
    """mass kg, com (3,) m in the body frame, inertia (6,) [Ixx Iyy Izz Ixy Ixz Iyz] kg m^2 about
    the centre of mass; `izz` is the sagittal (planar) moment of inertia."""

    name: str
    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @property
    def izz(self):
        return float(self.inertia[2])


@dataclasses.dataclass(frozen=True)
class OsimTransformAxis:
    name: str  # rotation1..3, translation1..3
    coordinates: tuple
    axis: np.ndarray
    function: OsimFunction | None


@dataclasses.dataclass(frozen=True)
class OsimJoint:
    """A joint between `parent` and `child` bodies. `location_in_parent` (3,) and
    `orientation_in_parent` (3,) place the joint frame in the parent body; `location` and
    `orientation` place it in the child body (OpenSim 3 names). `transform` lists a CustomJoint's
    transform axes (empty for other joints)."""

    name: str
    type: str
    parent: str
    child: str
    location_in_parent: np.ndarray
    orientation_in_parent: np.ndarray
    location: np.ndarray
    orientation: np.ndarray
    coordinates: tuple
    transform: tuple = ()

    def translation(self, value):
        """Translation (3,) of the child frame in the parent joint frame at coordinate `value`
        (CustomJoint translation axes; zero for other joints)."""
        out = np.zeros(3)
        for ax in self.transform:
            if ax.name.startswith("translation") and ax.function is not None:
                out = out + ax.axis * float(ax.function(value))
        return out


@dataclasses.dataclass(frozen=True)
class OsimModel:
    name: str
    gravity: np.ndarray
    bodies: dict
    joints: dict

    @property
    def total_mass(self):
        return float(sum(b.mass for b in self.bodies.values()))

    def joint_of_child(self, child):
        for j in self.joints.values():
            if j.child == child:
                return j
        raise KeyError(child)


def _frame_body(socket):
    """Body name from a socket path like '/bodyset/femur_r', '../femur_r' or 'ground'."""
    name = socket.strip().rstrip("/").split("/")[-1]
    return name


def _transform(element):
    st = element.find("SpatialTransform")
    if st is None:
        return ()
    axes = []
    for ta in st.findall("TransformAxis"):
        coords = tuple((_text(ta, "coordinates", "") or "").split())
        axes.append(OsimTransformAxis(ta.get("name"), coords, _floats(_text(ta, "axis", "0 0 0"), 3, "axis"), _function(ta)))
    return tuple(axes)


def _coordinates(element):
    block = element.find("coordinates")
    if block is None:
        block = element.find("CoordinateSet/objects")
    if block is None:
        return ()
    return tuple(c.get("name") for c in block.findall("Coordinate"))


_JOINT_TYPES = ("CustomJoint", "PinJoint", "WeldJoint", "SliderJoint", "PlanarJoint", "BallJoint", "FreeJoint", "UniversalJoint", "GimbalJoint", "EllipsoidJoint")


def _joint_v4(element):
    frames = {}
    for f in element.findall("frames/PhysicalOffsetFrame"):
        frames[f.get("name")] = (
            _frame_body(_text(f, "socket_parent", "")),
            _floats(_text(f, "translation", "0 0 0"), 3, "translation"),
            _floats(_text(f, "orientation", "0 0 0"), 3, "orientation"),
        )

    def resolve(socket):
        name = _frame_body(socket)
        if name in frames:
            return frames[name]
        return name, np.zeros(3), np.zeros(3)

    parent, lp, op = resolve(_text(element, "socket_parent_frame", ""))
    child, lc, oc = resolve(_text(element, "socket_child_frame", ""))
    return OsimJoint(element.get("name"), element.tag, parent, child, lp, op, lc, oc, _coordinates(element), _transform(element))


def _joint_v3(element, child):
    return OsimJoint(
        element.get("name"),
        element.tag,
        _frame_body(_text(element, "parent_body", "ground")),
        child,
        _floats(_text(element, "location_in_parent", "0 0 0"), 3, "location_in_parent"),
        _floats(_text(element, "orientation_in_parent", "0 0 0"), 3, "orientation_in_parent"),
        _floats(_text(element, "location", "0 0 0"), 3, "location"),
        _floats(_text(element, "orientation", "0 0 0"), 3, "orientation"),
        _coordinates(element),
        _transform(element),
    )


def read_osim(path) -> OsimModel:
    """Parse an .osim file into an `OsimModel` (bodies and joints by name)."""
    root = ET.parse(path).getroot()
    model = root.find("Model")
    if model is None:
        raise ValueError(f"{path}: no <Model> element")
    gravity = _floats(_text(model, "gravity", "0 -9.80665 0"), 3, "gravity")
    bodies, joints = {}, {}
    for b in model.iter("Body"):
        name = b.get("name")
        if name == "ground":
            continue
        mass = float(_text(b, "mass", "0"))
        com = _floats(_text(b, "mass_center", "0 0 0"), 3, f"body {name}: mass_center")
        inertia = _text(b, "inertia")
        if inertia is not None:
            inertia = _floats(inertia, 6, f"body {name}: inertia")
        else:  # OpenSim 3 fields
            inertia = np.asarray([float(_text(b, f"inertia_{k}", "0")) for k in ("xx", "yy", "zz", "xy", "xz", "yz")])
        bodies[name] = OsimBody(name, mass, com, inertia)
        jblock = b.find("Joint")  # OpenSim 3: the joint to the parent lives in the child body
        if jblock is not None:
            for j in jblock:
                if j.tag in _JOINT_TYPES:
                    joints[j.get("name")] = _joint_v3(j, name)
    js = model.find("JointSet/objects")
    if js is not None:
        for j in js:
            if j.tag in _JOINT_TYPES:
                joints[j.get("name")] = _joint_v4(j)
    return OsimModel(model.get("name", ""), gravity, bodies, joints)


def read_osim_bodies(path) -> OsimModel:
    """Bodies (mass, centre of mass in the body frame, inertia about it; `izz` planar) and joints
    (parent, child, `location_in_parent`, `location`, orientations, coordinates, CustomJoint
    transform functions) of an .osim model. Same as `read_osim`."""
    return read_osim(path)
