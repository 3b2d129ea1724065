"""Model files: loading, round trips through dump_model, shipped zoo files and bad input."""

import copy
import json
import math
import pathlib
import re

import jax
import numpy as np
import pytest
import tomllib
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxmbd
from jaxmbd import ModelError, dump_model, load_model, loads_model
from jaxmbd.io import zoo_names, zoo_path
from jaxmbd.models import ZOO
from jaxmbd.models.zoo import STANDARD

from helpers.paths import ROOT

DOCS = ROOT / "docs" / "model-format.md"


def assert_same_model(a, b):
    """Identical static structure and bit-identical leaves (dtype and shape included)."""
    leaves_a, tree_a = jax.tree_util.tree_flatten(a)
    leaves_b, tree_b = jax.tree_util.tree_flatten(b)
    assert tree_a == tree_b
    for x, y in zip(leaves_a, leaves_b):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(x, y)


# A model with every joint, driver, force and function kind; the TOML text leaves optional keys out.
RICH_TOML = """
name = "everything"
gravity = [0.0, -9.81]
alpha = 8.0
beta = 6

[[bodies]]
name = "a"
mass = 1.0
inertia = 0.1
q = [0.5, 0.0, 0.0]
qd = [0.0, 0.1, 0.2]

[[bodies]]
name = "b"
mass = 2
inertia = 0.2
q = [1.0, 0.5, 0.3]

[[bodies]]
name = "c"
mass = 0.5
inertia = 0.05
q = [1.5, 1.0, -0.2]

[[joints]]
type = "revolute"
name = "hinge"
bodies = ["ground", "a"]
points = [[0.0, 0.0], [-0.5, 0.0]]

[[joints]]
type = "translational"
bodies = ["a", "b"]
points = [[0.1, 0.0], [0.0, 0.0]]
axis = [1.0, 1.0]

[[joints]]
type = "rigid"
name = "weld"
bodies = ["b", "c"]
points = [[0.2, 0.0], [-0.1, 0.0]]
angle = 0.4

[[joints]]
type = "absolute"
name = "pin-c"
body = "c"
fix = ["x", "phi"]
values = [1.5, -0.2]

[[joints]]
type = "absolute"
name = "hold-b"
body = "b"

[[joints]]
type = "relative-angle"
name = "ra"
bodies = ["a", "c"]
angle = 0.1

[[joints]]
type = "distance"
name = "rope"
bodies = ["ground", "c"]
points = [[2.0, 2.0], [0.1, 0.0]]
length = 1.2

[[drivers]]
type = "angle"
name = "m1"
body = "a"
function = { kind = "linear", value = 0.0, rate = 1.0 }

[[drivers]]
type = "angle"
name = "m2"
body = "b"
function = { kind = "sine", amplitude = 0.5 }

[[drivers]]
type = "angle"
name = "m3"
body = "c"
function = { kind = "linear", rate = -2.0 }

[[drivers]]
type = "relative-angle"
name = "knee"
bodies = ["a", "b"]
function = { kind = "constant", value = 0.25 }

[[drivers]]
type = "coordinate"
name = "heel-y"
body = "c"
axis = "y"
point = [0.1, -0.05]
function = { kind = "spline", t = [0.0, 0.5, 1.0, 2.0], value = [0.0, 0.1, 0.0, -0.1] }

[[drivers]]
type = "coordinate"
name = "hip-x"
body = "a"
axis = "x"
function = 0.3

[[drivers]]
type = "distance"
name = "actuator"
bodies = ["ground", "b"]
points = [[0.0, 1.0], [0.0, 0.1]]
function = { kind = "spline", t = [0.0, 1.0, 2.0], value = [1.0, 1.1, 1.3] }

[[drivers]]
type = "point-offset"
name = "marker"
bodies = ["a", "c"]
points = [[0.0, 0.0], [0.1, 0.1]]
direction = [0.0, 2.0]
function = { kind = "sine", amplitude = 0.1, omega = 3.0, phase = 0.5, offset = 0.2 }

[[forces]]
type = "spring-damper"
name = "spring"
bodies = ["ground", "a"]
points = [[0.5, 0.5], [0.5, 0.0]]
k = 50.0
c = 2.0
l0 = 0.2
fa = -1.0

[[forces]]
type = "spring-damper"
bodies = ["a", "b"]
points = [[0.0, 0.0], [0.0, 0.0]]

[[forces]]
type = "rotational-spring-damper"
name = "torsion"
bodies = ["b", "a"]
k = 3.0
theta0 = 0.2

[[forces]]
type = "load"
name = "grf"
body = "c"
fx = 1.0
fy = { kind = "sine", amplitude = 100.0, omega = 6.0 }
px = { kind = "linear", value = 0.1, rate = 0.2 }
tz = { kind = "constant", value = -0.5 }
point_frame = "global"

[[forces]]
type = "load"
body = "b"
"""


def rich_builder_model():
    L, S, Sp, K = jaxmbd.Linear, jaxmbd.Sine, jaxmbd.Spline, jaxmbd.Constant
    return (
        jaxmbd.ModelBuilder(gravity=(0.0, -9.81), alpha=8.0, beta=6.0)
        .body("a", 1.0, 0.1, (0.5, 0.0, 0.0), (0.0, 0.1, 0.2))
        .body("b", 2.0, 0.2, (1.0, 0.5, 0.3))
        .body("c", 0.5, 0.05, (1.5, 1.0, -0.2))
        .revolute(("ground", "a"), ((0.0, 0.0), (-0.5, 0.0)), name="hinge")
        .translational(("a", "b"), ((0.1, 0.0), (0.0, 0.0)), axis=(1.0, 1.0))
        .rigid(("b", "c"), ((0.2, 0.0), (-0.1, 0.0)), angle=0.4, name="weld")
        .absolute("c", fix=("x", "phi"), values=(1.5, -0.2), name="pin-c")
        .absolute("b", name="hold-b")
        .relative_angle(("a", "c"), 0.1, name="ra")
        .distance(("ground", "c"), ((2.0, 2.0), (0.1, 0.0)), 1.2, name="rope")
        .angle_driver("a", L(0.0, 1.0), name="m1")
        .angle_driver("b", S(amplitude=0.5), name="m2")
        .angle_driver("c", L(rate=-2.0), name="m3")
        .relative_angle_driver(("a", "b"), K(0.25), name="knee")
        .coordinate_driver("c", "y", Sp([0.0, 0.5, 1.0, 2.0], [0.0, 0.1, 0.0, -0.1]), point=(0.1, -0.05), name="heel-y")
        .coordinate_driver("a", "x", 0.3, name="hip-x")
        .distance_driver(("ground", "b"), ((0.0, 1.0), (0.0, 0.1)), Sp([0.0, 1.0, 2.0], [1.0, 1.1, 1.3]), name="actuator")
        .point_offset_driver(("a", "c"), ((0.0, 0.0), (0.1, 0.1)), (0.0, 2.0), S(0.1, 3.0, 0.5, 0.2), name="marker")
        .spring_damper(("ground", "a"), ((0.5, 0.5), (0.5, 0.0)), k=50.0, c=2.0, l0=0.2, fa=-1.0, name="spring")
        .spring_damper(("a", "b"), ((0.0, 0.0), (0.0, 0.0)))
        .rotational_spring_damper(("b", "a"), k=3.0, theta0=0.2, name="torsion")
        .applied_load("c", fx=1.0, fy=S(100.0, 6.0), px=L(0.1, 0.2), tz=K(-0.5), point_frame="global", name="grf")
        .applied_load("b")
        .build()
    )


# loading and round trips --------------------------------------------------------------------
def test_rich_file_matches_builder():
    assert_same_model(loads_model(RICH_TOML), rich_builder_model())


def test_rich_model_round_trip():
    model = rich_builder_model()
    text = dump_model(model, name="everything")
    assert_same_model(loads_model(text), model)
    assert dump_model(loads_model(text), name="everything") == text


@pytest.mark.parametrize("name", sorted(ZOO))
def test_zoo_round_trip(name):
    model = ZOO[name]()
    assert_same_model(loads_model(dump_model(model)), model)


def test_zoo_round_trip_with_parameters():
    for model in (ZOO["double-pendulum"](l1=0.3, m2=2.0, theta1=-1.0, theta2=0.7), ZOO["four-bar"](theta0=1.1)):
        assert_same_model(loads_model(dump_model(model)), model)


def test_dump_is_valid_toml_with_exact_floats():
    model = ZOO["slider-crank"](omega=1 / 3, theta0=0.1 + 0.2)
    data = tomllib.loads(dump_model(model, name='odd "name"\n'))
    assert data["name"] == 'odd "name"\n'
    assert data["drivers"][0]["function"] == {"kind": "linear", "value": 0.1 + 0.2, "rate": 1 / 3}
    assert [b["name"] for b in data["bodies"]] == ["crank", "rod", "slider"]


def test_round_trip_preserves_loaded_values():
    model = loads_model(RICH_TOML)
    assert_same_model(loads_model(dump_model(model)), model)


def test_dump_rejects_generalized_force():
    model = jaxmbd.ModelBuilder().body("b", 1.0, 1.0, (0, 0, 0)).generalized_force(_zero_force, name="user").build()
    with pytest.raises(ModelError, match="'user'.*no model-file form"):
        dump_model(model)


def _zero_force(t, q, qd):
    return np.zeros((1, 3))


@pytest.mark.parametrize("name", sorted(ZOO))
def test_shipped_files_match_builders(name):
    assert name in zoo_names()
    path = zoo_path(name)
    assert path.is_file() and path.parent == pathlib.Path(jaxmbd.models.__file__).parent
    assert_same_model(load_model(path), ZOO[name]())
    assert_same_model(load_model(str(path)), load_model(zoo_path(name + ".toml")))


def test_zoo_path_unknown():
    with pytest.raises(ModelError, match="no zoo model named 'trebuchet'.*pendulum"):
        zoo_path("trebuchet")


def _docs_examples():
    blocks = re.findall(r"```toml\n(.*?)```", DOCS.read_text(), flags=re.S)
    return [b for b in blocks if "[[bodies]]" in b]


def test_docs_examples_load():
    shipped = set()
    for text in _docs_examples():
        model = loads_model(text, source="docs")
        name = tomllib.loads(text).get("name")
        if name in ZOO:
            assert_same_model(model, ZOO[name]())
            shipped.add(name)
    assert shipped == set(STANDARD)
    # the longer seed-mechanism files are listed by path
    docs = DOCS.read_text()
    assert all(f"`jaxmbd/models/{name}.toml`" in docs for name in set(ZOO) - shipped)


# bad input -----------------------------------------------------------------------------------
BASE = """
gravity = [0.0, -9.81]

[[bodies]]
name = "rod"
mass = 1.0
inertia = 0.0833
q = [0.5, 0.0, 0.0]

[[joints]]
type = "revolute"
name = "hinge"
bodies = ["ground", "rod"]
points = [[0.0, 0.0], [-0.5, 0.0]]

[[drivers]]
type = "angle"
name = "motor"
body = "rod"
function = { kind = "linear", value = 0.0, rate = 1.0 }
"""


def test_base_is_valid():
    model = loads_model(BASE)
    assert model.body_names == ("rod",) and model.ndof == 0


def _edit(old, new, count=1):
    assert BASE.count(old) >= count, old
    return BASE.replace(old, new, count)


J0 = r"broken\.toml: joints\[0\] \('hinge'\): "
D0 = r"broken\.toml: drivers\[0\] \('motor'\): "
B0 = r"broken\.toml: bodies\[0\] \('rod'\): "
EXTRA_BODY = '\n[[bodies]]\nname = "rod"\nmass = 1.0\ninertia = 1.0\nq = [0.0, 0.0, 0.0]\n'
BROKEN = {
    "unknown key": (
        _edit("points =", "pionts ="),
        J0 + re.escape("unknown key 'pionts'; allowed keys are ['bodies', 'name', 'points', 'type']"),
    ),
    "unknown top-level key": ("gravty = [0.0, 1.0]\n" + BASE, r"broken\.toml: unknown key 'gravty'; allowed keys"),
    "unknown body key": (_edit("inertia =", "inertial ="), B0 + "unknown key 'inertial'"),
    "unknown function key": (_edit("rate =", "rat ="), D0 + "function: unknown key 'rat'; allowed keys"),
    "unknown joint type": (_edit('"revolute"', '"hinge"'), J0 + r"type: unknown type 'hinge'; choose one of \["),
    "unknown driver type": (_edit('"angle"', '"torque"'), D0 + "type: unknown type 'torque'"),
    "unknown function kind": (_edit('"linear"', '"cubic"'), D0 + "function: kind: unknown function kind 'cubic'"),
    "missing points": (_edit("points = [[0.0, 0.0], [-0.5, 0.0]]", ""), J0 + "missing required key 'points'"),
    "missing mass": (_edit("mass = 1.0", ""), B0 + "missing required key 'mass'"),
    "missing bodies": ("gravity = [0.0, -9.81]\n", r"broken\.toml: missing required key 'bodies'"),
    "missing type": (_edit('type = "revolute"', ""), J0 + "missing required key 'type'"),
    "missing kind": (_edit('kind = "linear", ', ""), D0 + "function: missing required key 'kind'"),
    "missing spline value": (
        _edit('kind = "linear", value = 0.0, rate = 1.0', 'kind = "spline", t = [0.0, 1.0]'),
        D0 + "function: missing required key 'value'",
    ),
    "points not 2x2": (_edit("[[0.0, 0.0], [-0.5, 0.0]]", "[[0.0, 0.0]]"), J0 + "points: expected a 2x2 array"),
    "points 2x3": (_edit("[-0.5, 0.0]]", "[-0.5, 0.0, 1.0]]"), J0 + "points: expected a 2x2 array"),
    "q too short": (_edit("q = [0.5, 0.0, 0.0]", "q = [0.5, 0.0]"), B0 + "q: expected a list of 3 numbers"),
    "gravity scalar": (_edit("gravity = [0.0, -9.81]", "gravity = -9.81"), r"broken\.toml: gravity: expected a list of 2"),
    "mass string": (_edit("mass = 1.0", 'mass = "heavy"'), B0 + "mass: expected a number, got 'heavy'"),
    "mass bool": (_edit("mass = 1.0", "mass = true"), B0 + "mass: expected a number, got True"),
    "point string": (_edit("[-0.5, 0.0]]", '[-0.5, "0"]]'), J0 + "points: expected a 2x2 array of numbers"),
    "rate list": (_edit("rate = 1.0", "rate = [1.0]"), D0 + r"function: rate: expected a number, got \[1.0\]"),
    "mass inf": (_edit("mass = 1.0", "mass = inf"), B0 + "mass: expected a finite number"),
    "q nan": (_edit("q = [0.5, 0.0, 0.0]", "q = [nan, 0.0, 0.0]"), B0 + "q: expected a finite number"),
    "unknown body in joint": (_edit('["ground", "rod"]', '["ground", "rdo"]'), J0 + "bodies: unknown body 'rdo'; bodies are \\['rod'\\]"),
    "unknown body in driver": (_edit('body = "rod"', 'body = "arm"'), D0 + "body: unknown body 'arm'"),
    "duplicate body": (BASE + EXTRA_BODY, r"broken\.toml: bodies\[1\] \('rod'\): name: duplicate body name 'rod'"),
    "body named ground": (_edit('name = "rod"', 'name = "ground"'), "bodies\\[0\\] \\('ground'\\): name: duplicate body name"),
    "duplicate constraint name": (_edit('name = "motor"', 'name = "hinge"'), r"drivers\[0\] \('hinge'\): name: duplicate name 'hinge'"),
    "zero mass": (_edit("mass = 1.0", "mass = 0"), B0 + "mass: must be positive, got 0.0"),
    "negative inertia": (_edit("inertia = 0.0833", "inertia = -1.0"), B0 + "inertia: must be positive"),
    "negative alpha": ("alpha = -1.0\n" + BASE, r"broken\.toml: alpha: must be at least 0.0"),
    "toml syntax": (_edit("mass = 1.0", "mass = = 1.0"), r"broken\.toml: TOML syntax error: .*line 6"),
    "duplicate toml key": (_edit("mass = 1.0", "mass = 1.0\nmass = 2.0"), r"broken\.toml: TOML syntax error"),
    "joints not tables": ("joints = 3\n" + BASE.split("[[joints]]")[0], r"broken\.toml: joints: expected an array of tables"),
    "same body twice": (_edit('["ground", "rod"]', '["rod", "rod"]'), J0 + re.escape("bodies: expected two different bodies, got ['rod', 'rod']")),
    "zero axis": (
        _edit('type = "revolute"', 'type = "translational"\naxis = [0.0, 0.0]'),
        J0 + "axis must be non-zero",
    ),
    "absolute values length": (
        BASE + '\n[[joints]]\ntype = "absolute"\nname = "fix"\nbody = "rod"\nfix = ["x", "y"]\nvalues = [1.0]\n',
        r"joints\[1\] \('fix'\): values: expected a list of 2 numbers",
    ),
    "absolute bad fix": (
        BASE + '\n[[joints]]\ntype = "absolute"\nbody = "rod"\nfix = ["x", "z"]\n',
        r"joints\[1\]: fix: expected distinct entries",
    ),
    "negative length": (
        BASE + '\n[[joints]]\ntype = "distance"\nbodies = ["ground", "rod"]\npoints = [[0.0, 0.0], [0.0, 0.0]]\nlength = -1.0\n',
        r"joints\[1\]: length: must be positive",
    ),
    "coordinate axis": (
        _edit('type = "angle"', 'type = "coordinate"\naxis = "z"'),
        D0 + r"axis: expected one of \['x', 'y'\], got 'z'",
    ),
    "spline not increasing": (
        _edit('kind = "linear", value = 0.0, rate = 1.0', 'kind = "spline", t = [0.0, 1.0, 1.0], value = [0.0, 1.0, 2.0]'),
        D0 + "function: t: knot times must be strictly increasing",
    ),
    "spline lengths": (
        _edit('kind = "linear", value = 0.0, rate = 1.0', 'kind = "spline", t = [0.0, 1.0, 2.0], value = [0.0, 1.0]'),
        D0 + "function: value: expected a list of 3 numbers",
    ),
    "load frame": (
        BASE + '\n[[forces]]\ntype = "load"\nname = "push"\nbody = "rod"\npoint_frame = "world"\n',
        r"forces\[0\] \('push'\): point_frame: expected one of \['body', 'global'\]",
    ),
    "huge integer": (_edit("mass = 1.0", "mass = 1" + "0" * 400), "mass: expected a finite number"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_file(tmp_path, case):
    text, pattern = BROKEN[case]
    path = tmp_path / "broken.toml"
    path.write_text(text)
    with pytest.raises(ModelError, match=pattern):
        load_model(path)


def test_error_names_string_source():
    with pytest.raises(ModelError, match=r"^<string>: bodies\[0\] \('rod'\): mass"):
        loads_model(_edit("mass = 1.0", "mass = -1.0"))


def test_missing_file(tmp_path):
    with pytest.raises(ModelError, match=r"nothere\.toml: cannot read model file"):
        load_model(tmp_path / "nothere.toml")


def test_model_error_is_value_error():
    assert issubclass(ModelError, ValueError)


# random mutations: a model or a ModelError, never anything else -------------------------------
def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{ " + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"


def _toml_text(data):
    """TOML for a parsed model tree: scalars first, then arrays of tables."""
    tables = {k: v for k, v in data.items() if isinstance(v, list) and v and all(isinstance(t, dict) for t in v)}
    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in data.items() if k not in tables]
    for section, items in tables.items():
        for table in items:
            lines += ["", f"[[{json.dumps(section)}]]"] + [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _paths(tree, prefix=()):
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(tree, list) else ()
    for key, value in items:
        yield prefix + (key,)
        yield from _paths(value, prefix + (key,))


VALUES = st.one_of(
    st.text(max_size=4),
    st.integers(-3, 3),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e3, -1e-3),
    st.booleans(),
    st.lists(st.floats(-2, 2), max_size=4),
    st.lists(st.lists(st.integers(-2, 2), max_size=3), max_size=3),
    st.lists(st.text(max_size=3), max_size=3),
    st.just({}),
    st.sampled_from(["ground", "a", "b", "c", "x", "phi", "global", "linear", "spline", "revolute", "load"]),
    st.sampled_from([{"kind": "spline", "t": [0.0, 1.0], "value": [1.0]}, {"kind": "sine"}, {"kind": 3}]),
)
KEYS = st.one_of(st.sampled_from(["name", "type", "kind", "k", "points", "bodies", "body", "fix", "t", "mass"]), st.text(max_size=4))


@st.composite
def mutated(draw):
    data = tomllib.loads(RICH_TOML)
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_paths(data))
        path = draw(st.sampled_from(paths))
        parent = data
        for key in path[:-1]:
            parent = parent[key]
        key = path[-1]
        op = draw(st.sampled_from(["delete", "replace", "rename"]))
        if op == "delete":
            del parent[key]
        elif op == "replace" or isinstance(parent, list):
            # a copy: sampled dicts are shared objects, and a shared one mutated into itself
            # would make the tree cyclic
            parent[key] = copy.deepcopy(draw(VALUES))
        else:
            parent[draw(KEYS)] = parent.pop(key)
    return _toml_text(data)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutations_load_or_raise_model_error(text):
    try:
        model = loads_model(text, source="mutant.toml")
    except ModelError as e:
        assert str(e).startswith("mutant.toml: ")
    else:
        assert isinstance(model, jaxmbd.Model)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, len(RICH_TOML)), st.integers(0, 40), st.text(max_size=3))
def test_text_splices_load_or_raise_model_error(start, length, insert):
    text = RICH_TOML[:start] + insert + RICH_TOML[start + length :]
    try:
        loads_model(text)
    except ModelError:
        pass
