"""Model files in TOML: `load_model`, `loads_model`, `dump_model` and the shipped zoo files.

The format is documented in docs/model-format.md. Reading validates every table before any
array is built, and raises `ModelError` naming the file, the table (`joints[2] ('hinge')`) and
the key at fault. Writing recovers the file-order entries from the grouped `Model`, so that
`loads_model(dump_model(m))` has the same leaves and static structure as `m`.
"""

import importlib.resources
import math
import os
import pathlib
import re
import tomllib
from typing import Any, NoReturn

import jax
import numpy as np

from .. import _constraints as C
from .._builder import ModelBuilder
from .._errors import ModelError
from .._contact import FRICTION_MODELS, NORMAL_LAWS, CircleContact, GroundContact
from .._forces import AppliedLoad, RotationalSpringDamper, SpringDamper
from .._functions import Constant, Linear, Sine, Spline
from .._model import Model
from .._validate import PHYSICAL_BOUNDS

# Kinds of values a key may hold; `_parse_value` converts and checks each. POSITIVE: a number in
# the physical range that `PHYSICAL_BOUNDS` gives for its key (mass, inertia, length).
BODY, PAIR, POINTS, VEC2, NUMBER, POSITIVE, FUNCTION, FIX, VALUES, AXIS, FRAME, LAW, FRICTION = (
    "body", "pair", "points", "vec2", "number", "positive", "function", "fix", "values", "axis", "frame", "law",
    "friction",
)

# file type -> (ModelBuilder method, required keys, optional keys); keys are the method's arguments.
JOINTS = {
    "revolute": ("revolute", {"bodies": PAIR, "points": POINTS}, {}),
    "translational": ("translational", {"bodies": PAIR, "points": POINTS, "axis": VEC2}, {"angle": NUMBER}),
    "rigid": ("rigid", {"bodies": PAIR, "points": POINTS}, {"angle": NUMBER}),
    "absolute": ("absolute", {"body": BODY}, {"fix": FIX, "values": VALUES}),
    "relative-angle": ("relative_angle", {"bodies": PAIR, "angle": NUMBER}, {}),
    "distance": ("distance", {"bodies": PAIR, "points": POINTS, "length": POSITIVE}, {}),
}
DRIVERS = {
    "angle": ("angle_driver", {"body": BODY, "function": FUNCTION}, {}),
    "relative-angle": ("relative_angle_driver", {"bodies": PAIR, "function": FUNCTION}, {}),
    "coordinate": ("coordinate_driver", {"body": BODY, "axis": AXIS, "function": FUNCTION}, {"point": VEC2}),
    "distance": ("distance_driver", {"bodies": PAIR, "points": POINTS, "function": FUNCTION}, {}),
    "relative-coordinate": (
        "relative_coordinate_driver", {"bodies": PAIR, "axis": AXIS, "function": FUNCTION}, {"points": POINTS},
    ),
    "point-offset": (
        "point_offset_driver", {"bodies": PAIR, "points": POINTS, "direction": VEC2, "function": FUNCTION}, {},
    ),
}
FORCES = {
    "spring-damper": (
        "spring_damper", {"bodies": PAIR, "points": POINTS}, {"k": NUMBER, "c": NUMBER, "l0": NUMBER, "fa": NUMBER},
    ),
    "rotational-spring-damper": (
        "rotational_spring_damper", {"bodies": PAIR}, {"k": NUMBER, "c": NUMBER, "theta0": NUMBER, "torque": NUMBER},
    ),
    "load": (
        "applied_load", {"body": BODY},
        {"fx": FUNCTION, "fy": FUNCTION, "px": FUNCTION, "py": FUNCTION, "tz": FUNCTION, "point_frame": FRAME},
    ),
}
# [[contact]] tables (docs/contact.md); the builder checks the values.
_CONTACT_LAWS = {
    "stiffness": NUMBER, "exponent": NUMBER, "law": LAW, "damping": NUMBER, "mu": NUMBER, "smoothing": NUMBER,
    "friction": FRICTION, "approach_velocity": NUMBER, "tangential_stiffness": NUMBER,
}
CONTACTS = {
    "ground": (
        "ground_contact", {"body": BODY, "point": VEC2, "radius": NUMBER, "stiffness": NUMBER},
        {**_CONTACT_LAWS, "ground_height": NUMBER, "ground_angle": NUMBER},
    ),
    "circle": ("circle_contact", {"bodies": PAIR, "points": POINTS, "radii": VEC2, "stiffness": NUMBER}, _CONTACT_LAWS),
}
SECTIONS = {"joints": JOINTS, "drivers": DRIVERS, "forces": FORCES, "contact": CONTACTS}
# function kind -> (class, {key: default}); spline keys are required (default None).
FUNCTIONS = {
    "constant": (Constant, {"value": 0.0}),
    "linear": (Linear, {"value": 0.0, "rate": 0.0}),
    "sine": (Sine, {"amplitude": 1.0, "omega": 1.0, "phase": 0.0, "offset": 0.0}),
    "spline": (Spline, {"t": None, "value": None}),
}
TOP_KEYS = ("name", "gravity", "alpha", "beta", "bodies", "joints", "drivers", "forces", "contact")
BODY_KEYS = {"name": None, "mass": POSITIVE, "inertia": POSITIVE, "q": (3,), "qd": (3,)}
#: Largest magnitude of any number in a model file: beyond it a value is an overflow or a typing
#: error (stiffnesses of 1e8 N/m are common; 1e308 squared is inf).
MAX_MAGNITUDE = 1e12


# reading ---------------------------------------------------------------------------------------
def load_model(path: str | os.PathLike[str]) -> Model:
    """Read a model file (TOML, SI units, radians). **Raises:** `ModelError` naming file, table, key."""
    path = os.fspath(path)
    try:
        raw = pathlib.Path(path).read_bytes()
    except OSError as e:
        raise ModelError(f"{path}: cannot read model file: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise ModelError(f"{path}: line {line}: binary content, not UTF-8 text (byte {raw[e.start]:#04x}); a model file is TOML") from None
    return loads_model(text, source=path)


def loads_model(text: str, source: str = "<string>") -> Model:
    """Parse model-file text; `source` names it in error messages."""
    if not text.strip():
        raise ModelError(f"{source}: line 1: empty file; a model file needs at least one [[bodies]] table")
    try:
        data = tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as e:
        where = "" if "line" in str(e) else f" (line {text.rstrip().count(chr(10)) + 1}, the last: the file may be truncated)"
        raise ModelError(f"{source}: TOML syntax error: {e}{where}") from None
    return _Reader(source).model(data)


class _Reader:
    def __init__(self, source):
        self.source = source

    def fail(self, where, message) -> NoReturn:
        raise ModelError(f"{self.source}: {where}: {message}" if where else f"{self.source}: {message}")

    def keys(self, where, table, required, optional):
        if not isinstance(table, dict):
            self.fail(where, f"expected a table, got {_show(table)}")
        allowed = sorted(set(required) | set(optional))
        for key in table:
            if key not in allowed:
                self.fail(where, f"unknown key {key!r}; allowed keys are {allowed}")
        for key in required:
            if key not in table:
                self.fail(where, f"missing required key {key!r}")

    def model(self, data):
        self.keys("", data, ("bodies",), TOP_KEYS)
        if "name" in data and not isinstance(data["name"], str):
            self.fail("name", f"expected a string, got {_show(data['name'])}")
        gravity = self.array("gravity", data.get("gravity", [0.0, -9.81]), (2,))
        alpha, beta = (self.number(k, data.get(k, 5.0), minimum=0.0) for k in ("alpha", "beta"))
        builder = ModelBuilder(gravity=gravity, alpha=alpha, beta=beta)
        bodies = self.tables("bodies", data["bodies"])
        if not bodies:
            self.fail("bodies", "a model needs at least one body")
        self.bodies = ["ground"]
        for i, table in enumerate(bodies):
            self.body(builder, f"bodies[{i}]", table)
        self.names = set()
        for section, types in SECTIONS.items():
            for i, table in enumerate(self.tables(section, data.get(section, []))):
                self.entry(builder, section, i, table, types)
        return builder.build()

    def tables(self, section, value):
        if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
            self.fail(section, f"expected an array of tables ([[{section}]]), got {_show(value)}")
        return value

    def body(self, builder, where, table):
        name = table.get("name") if isinstance(table, dict) else None
        if isinstance(name, str):
            where = f"{where} ({name!r})"
        self.keys(where, table, ("name", "mass", "inertia", "q"), BODY_KEYS)
        if not isinstance(name, str) or not name:
            self.fail(where, f"name: expected a non-empty string, got {_show(name)}")
        if name in self.bodies:
            self.fail(where, f"name: duplicate body name {name!r}")
        mass, inertia = (self.number(f"{where}: {k}", table[k], quantity=k) for k in ("mass", "inertia"))
        q = self.array(f"{where}: q", table["q"], (3,))
        qd = self.array(f"{where}: qd", table.get("qd", [0.0, 0.0, 0.0]), (3,))
        self.wrap(where, lambda: builder.body(name, mass, inertia, q, qd))
        self.bodies.append(name)

    def entry(self, builder, section, index, table, types):
        where = f"{section}[{index}]"
        name = table.get("name")
        if isinstance(name, str):
            where = f"{where} ({name!r})"
        kind = table.get("type")
        if kind is None:
            self.fail(where, "missing required key 'type'")
        if not isinstance(kind, str) or kind not in types:
            self.fail(where, f"type: unknown type {_show(kind)}; choose one of {sorted(types)}")
        method, required, optional = types[kind]
        self.keys(where, table, ("type", *required), {"name": None, **required, **optional})
        if name is not None:
            if not isinstance(name, str) or not name:
                self.fail(where, f"name: expected a non-empty string, got {_show(name)}")
            if name in self.names:
                self.fail(where, f"name: duplicate name {name!r}")
            self.names.add(name)
        kwargs: dict[str, Any] = {"name": name}
        for key, kind_of in {**required, **optional}.items():
            if key in table:
                kwargs[key] = self.value(f"{where}: {key}", kind_of, table[key], kwargs, key)
        self.wrap(where, lambda: getattr(builder, method)(**kwargs))

    def wrap(self, where, call):
        try:
            call()
        except ModelError as e:  # the builder names the entry itself: keep only the message
            self.fail(where, re.sub(r"^(body|joint|driver|force|contact) '[^']*': ", "", str(e)))

    # values ------------------------------------------------------------------------------------
    def value(self, where, kind, value, previous, key=None):
        if kind == BODY:
            return self.body_name(where, value)
        if kind == PAIR:
            if not isinstance(value, list) or len(value) != 2:
                self.fail(where, f"expected two body names, got {_show(value)}")
            if value[0] == value[1]:
                self.fail(where, f"expected two different bodies, got {_show(value)}")
            return [self.body_name(where, v) for v in value]
        if kind == POINTS:
            return self.array(where, value, (2, 2))
        if kind == VEC2:
            return self.array(where, value, (2,))
        if kind in (NUMBER, POSITIVE):
            return self.number(where, value, quantity=key if kind == POSITIVE else None)
        if kind == FUNCTION:
            return self.function(where, value)
        if kind == FIX:
            ok = isinstance(value, list) and value and all(v in ("x", "y", "phi") for v in value)
            if not ok or len(set(value)) != len(value):
                self.fail(where, f"expected distinct entries of ['x', 'y', 'phi'], got {_show(value)}")
            return value
        if kind == VALUES:
            return self.array(where, value, (len(previous.get("fix", "xyz")),))
        choices = {AXIS: ("x", "y"), FRAME: ("body", "global"), LAW: NORMAL_LAWS, FRICTION: FRICTION_MODELS}[kind]
        if value not in choices:
            self.fail(where, f"expected one of {list(choices)}, got {_show(value)}")
        return value

    def body_name(self, where, value):
        if value not in self.bodies:
            self.fail(where, f"unknown body {_show(value)}; bodies are {self.bodies[1:]} and 'ground'")
        return value

    def number(self, where, value, quantity=None, minimum=None):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, f"expected a number, got {_show(value)}")
        try:
            x = float(value)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            self.fail(where, f"expected a finite number, got {_show(value)}")
        if abs(x) > MAX_MAGNITUDE:
            self.fail(where, f"{x!r} is beyond +-{MAX_MAGNITUDE:g}: an overflow or a typing error")
        problem = None if quantity is None else PHYSICAL_BOUNDS[quantity].violation(x)
        if problem is not None:
            self.fail(where, problem)
        if minimum is not None and x < minimum:
            self.fail(where, f"must be at least {minimum!r}, got {x!r}")
        return x

    def array(self, where, value, shape) -> list[Any]:
        """Nested lists of finite numbers of the given shape, as nested lists of floats."""
        n = "x".join(map(str, shape))
        expected = f"a list of {n} numbers" if len(shape) == 1 else f"a {n} array of numbers"

        def check(v, shape) -> Any:
            if not shape:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    self.fail(where, f"expected {expected}, got {_show(value)}")
                return self.number(where, v)
            if not isinstance(v, list) or len(v) != shape[0]:
                self.fail(where, f"expected {expected}, got {_show(value)}")
            return [check(x, shape[1:]) for x in v]

        return check(value, shape)

    def function(self, where, table):
        if not isinstance(table, dict):
            if isinstance(table, (int, float)) and not isinstance(table, bool):
                return Constant(self.number(where, table))
            self.fail(where, f"expected a function table {{ kind = ... }} or a number, got {_show(table)}")
        kind = table.get("kind")
        if kind is None:
            self.fail(where, "missing required key 'kind'")
        if not isinstance(kind, str) or kind not in FUNCTIONS:
            self.fail(where, f"kind: unknown function kind {_show(kind)}; choose one of {sorted(FUNCTIONS)}")
        cls, defaults = FUNCTIONS[kind]
        required = [k for k, d in defaults.items() if d is None]
        self.keys(where, table, ("kind", *required), ("kind", *defaults))
        if cls is Spline:
            t, value = (table[k] for k in ("t", "value"))
            n = len(t) if isinstance(t, list) else 0
            if n < 2:
                self.fail(f"{where}: t", f"expected a list of at least 2 knot times, got {_show(t)}")
            t, value = self.array(f"{where}: t", t, (n,)), self.array(f"{where}: value", value, (n,))
            if not all(b > a for a, b in zip(t, t[1:])):
                self.fail(f"{where}: t", f"knot times must be strictly increasing, got {t}")
            return Spline(np.asarray(t), np.asarray(value))
        return cls(**{k: self.number(f"{where}: {k}", table.get(k, d)) for k, d in defaults.items()})


def _show(value, limit=60):
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# writing ---------------------------------------------------------------------------------------
_JOINT_TYPES = {
    C.Revolute: "revolute", C.Translational: "translational", C.Rigid: "rigid", C.Absolute: "absolute",
    C.RelativeAngle: "relative-angle", C.Distance: "distance",
}
_DRIVER_TYPES = {
    C.AngleDriver: "angle", C.RelativeAngleDriver: "relative-angle", C.CoordinateDriver: "coordinate",
    C.DistanceDriver: "distance", C.PointOffsetDriver: "point-offset", C.RelativeCoordinateDriver: "relative-coordinate",
}
_ONE_BODY = (C.AngleDriver, C.CoordinateDriver)


def dump_model(model: Model, name: str | None = None) -> str:
    """TOML text of a model that `loads_model` reads back to an equal model (same leaves and
    static structure). **Raises:** `ModelError` for elements with no file form (user constraint
    families or functions, `generalized_force`)."""
    host = jax.tree_util.tree_map(np.asarray, model)
    bodies = ["ground", *model.body_names]
    out = [] if name is None else [f"name = {_toml(name)}"]
    out += [f"gravity = {_toml(host.gravity)}", f"alpha = {_toml(host.alpha)}", f"beta = {_toml(host.beta)}"]
    for i, body in enumerate(model.body_names):
        fields = dict(name=body, mass=host.mass[i], inertia=host.inertia[i], q=host.q0[i], qd=host.qd0[i])
        out += ["", "[[bodies]]", *(f"{k} = {_toml(v)}" for k, v in fields.items())]
    for section, families, types in (("joints", host.joints, _JOINT_TYPES), ("drivers", host.drivers, _DRIVER_TYPES)):
        for entry in _entries(families, types, bodies):
            out += ["", f"[[{section}]]", *(f"{k} = {_toml(v)}" for k, v in entry.items())]
    contacts = [f for f in host.forces if isinstance(f, (GroundContact, CircleContact))]
    for force in host.forces:
        if not isinstance(force, (GroundContact, CircleContact)):
            out += ["", "[[forces]]", *(f"{k} = {_toml(v)}" for k, v in _force(force, bodies).items())]
    for contact in contacts:
        out += ["", "[[contact]]", *(f"{k} = {_toml(v)}" for k, v in _contact(contact, bodies).items())]
    return "\n".join(out) + "\n"


def _entries(families, types, bodies):
    """File-order tables of a tuple of constraint families; absolute entries merged by name."""
    entries, absolute = [], {}
    for g in families:
        if type(g) not in types:
            raise ModelError(f"constraint family {type(g).__name__} has no model-file form")
        for k, (name, bi, bj) in enumerate(zip(g.names, g.body_i, g.body_j)):
            if isinstance(g, C.Absolute):
                if name not in absolute:
                    absolute[name] = {"type": "absolute", "name": name, "body": bodies[bi], "fix": [], "values": []}
                    entries.append(absolute[name])
                absolute[name]["fix"].append(("x", "y", "phi")[g.component[k]])
                absolute[name]["values"].append(g.value[k])
                continue
            entry = {"type": types[type(g)], "name": name}
            if isinstance(g, _ONE_BODY):
                entry["body"] = bodies[bi]
            else:
                entry["bodies"] = [bodies[bi], bodies[bj]]
            points = [p[k] for p in g.points()]
            if len(points) == 2:
                entry["points"] = points
            elif len(points) == 1:
                entry["point"] = points[0]
            if isinstance(g, (C.CoordinateDriver, C.RelativeCoordinateDriver)):
                entry["axis"] = ("x", "y")[g.coordinate[k]]
            for field in ("axis", "direction", "angle", "length"):
                if isinstance(getattr(g, field, None), np.ndarray):
                    entry[field] = getattr(g, field)[k]
            if isinstance(g, C.AbstractDriver):
                entry["function"] = _function(jax.tree_util.tree_map(lambda x: x[k], g.function))
            entries.append(entry)
    return entries


def _force(force, bodies):
    entry = {"name": force.name}
    if isinstance(force, SpringDamper):
        entry |= {"type": "spring-damper", "bodies": [bodies[force.body_i], bodies[force.body_j]]}
        entry |= {"points": [force.points_i, force.points_j], "k": force.k, "c": force.c}
        return entry | {"l0": force.l0, "fa": force.fa}
    if isinstance(force, RotationalSpringDamper):
        entry |= {"type": "rotational-spring-damper", "bodies": [bodies[force.body_i], bodies[force.body_j]]}
        return entry | {"k": force.k, "c": force.c, "theta0": force.theta0, "torque": force.torque}
    if isinstance(force, AppliedLoad):
        entry |= {"type": "load", "body": bodies[force.body], "point_frame": force.point_frame}
        for key in ("fx", "fy", "px", "py", "tz"):
            if getattr(force, key) is not None:
                entry[key] = _function(getattr(force, key))
        return entry
    raise ModelError(f"force {force.name!r} ({type(force).__name__}) has no model-file form")


def _contact(contact, bodies):
    entry = {"name": contact.name}
    if isinstance(contact, GroundContact):
        entry |= {"type": "ground", "body": bodies[contact.body_j], "point": contact.point, "radius": contact.radius}
        entry |= {"ground_height": contact.ground_height, "ground_angle": contact.ground_angle}
    else:
        entry |= {"type": "circle", "bodies": [bodies[contact.body_i], bodies[contact.body_j]]}
        entry |= {"points": [contact.point_i, contact.point_j], "radii": [contact.radius_i, contact.radius_j]}
    unused = ("smoothing",) if contact.friction == "bristle" else ("tangential_stiffness",)  # the friction law's own terms only
    return entry | {key: getattr(contact, key) for key in _CONTACT_LAWS if key not in unused}


def _function(fn):
    for kind, (cls, defaults) in FUNCTIONS.items():
        if type(fn) is cls:
            if cls is Spline:
                return _Inline(kind=kind, t=fn.t, value=fn.values)
            return _Inline(kind=kind, **{k: getattr(fn, k) for k in defaults})
    raise ModelError(f"function {type(fn).__name__} has no model-file form")


class _Inline(dict):
    """A TOML inline table."""


def _toml(value):
    if isinstance(value, _Inline):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, (list, tuple)) or (isinstance(value, np.ndarray) and value.ndim):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(float(value))


def _string(text):
    escapes = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\t": "\\t", "\r": "\\r", "\b": "\\b", "\f": "\\f"}
    out = (escapes.get(c) or (f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c) for c in text)
    return '"' + "".join(out) + '"'


# shipped files ---------------------------------------------------------------------------------
def zoo_names() -> list[str]:
    """Names of the model files shipped in `jaxmbd.models` (e.g. "double-pendulum")."""
    files = importlib.resources.files("jaxmbd.models").iterdir()
    return sorted(f.name[:-5] for f in files if f.name.endswith(".toml"))


def zoo_path(name: str) -> pathlib.Path:
    """Installed path of the shipped model file `name` (with or without ".toml")."""
    stem = name[:-5] if name.endswith(".toml") else name
    resource = importlib.resources.files("jaxmbd.models").joinpath(f"{stem}.toml")
    if not resource.is_file():
        raise ModelError(f"no zoo model named {name!r}; shipped models are {zoo_names()}")
    return pathlib.Path(str(resource))
