"""The OpenSim model reader (2.x, 3.x, 4.x XML), OpenSim's functions and forward kinematics:
against OpenSim 4.6 where it is installed, against the same subject in two XML generations,
and every malformed model refused with the file, the line and the element path."""

import os
import re

import numpy as np
import pytest
from helpers.opensim_cases import MODELS
from helpers.oracle import set_coordinates
from helpers.paths import SUBJECT01 as SUBJECT01_FOLDER
from helpers.paths import needs_shared

from jaxmbd.biomech import PlausibilityError, SagittalModel
from jaxmbd.biomech.checks import check_segments
from jaxmbd.biomech.legs import legs
from jaxmbd.biomech.opensim_kinematics import ModelKinematics
from jaxmbd.datasets import DataFormatError, read_osim
from jaxmbd.datasets.osim_functions import evaluate, fmm_coefficients

needs_models = needs_shared
ALL = sorted(f for f in os.listdir(MODELS) if f.endswith(".osim")) if os.path.isdir(MODELS) else []
SUBJECT01 = str(SUBJECT01_FOLDER / "subject01.osim")
V3 = os.path.join(MODELS, "gait10dof18musc_subject01_v30000.osim")


@needs_models
@pytest.mark.parametrize("model", ALL)
def test_every_shared_model_reads_with_its_coordinates_and_legs(model):
    osim = read_osim(os.path.join(MODELS, model))
    assert osim.version in (20303, 30000, 40000) and len(osim.bodies) == len(osim.joints)
    sag = SagittalModel(osim)
    found = legs(sag)
    assert set(found) == ({"r"} if model.startswith("leg6dof") else {"r", "l"})
    for leg in found.values():  # unscaled adult models: thigh and shank 0.39-0.46 m
        assert 0.35 < np.linalg.norm(leg.thigh.distal) < 0.5 and 0.35 < np.linalg.norm(leg.shank.distal) < 0.5
    assert check_segments(sag) == []


@needs_models
def test_the_same_subject_in_3x_and_4x_xml_has_the_same_kinematics():
    a, b = ModelKinematics(read_osim(SUBJECT01)), ModelKinematics(read_osim(V3))
    assert a.coordinates == b.coordinates
    c = a.default + np.random.default_rng(3).uniform(-0.5, 0.5, (20, len(a.coordinates)))
    ta, tb = a.transforms(c), b.transforms(c)
    for body in a.bodies:
        np.testing.assert_allclose(ta[body][1], tb[body][1], atol=1e-6, err_msg=body)  # the 3.x file rounds to 1e-7 m
        np.testing.assert_allclose(ta[body][0], tb[body][0], atol=1e-9, err_msg=body)


def test_fmm_spline_reproduces_a_cubic_and_its_end_conditions():
    """The Forsythe-Malcolm-Moler spline is exact for cubics (its end condition matches the
    third derivative of the cubic through four end knots)."""
    x = np.array([-1.0, -0.4, 0.1, 0.5, 1.2, 2.0])
    cubic = lambda t: 0.3 * t**3 - t**2 + 0.5 * t - 2
    b, c, d = fmm_coefficients(x, cubic(x))
    t = np.linspace(-1, 2, 31)
    i = np.clip(np.searchsorted(x, t, side="right") - 1, 0, x.size - 1)
    h = t - x[i]
    np.testing.assert_allclose(cubic(x)[i] + h * (b[i] + h * (c[i] + h * d[i])), cubic(t), atol=1e-12)


@pytest.mark.parametrize("kind", ["SimmSpline", "PiecewiseLinearFunction", "PiecewiseConstantFunction"])
@pytest.mark.parametrize("n", [2, 3, 4, 7])
def test_functions_equal_opensim(opensim, kind, n):
    from types import MappingProxyType

    from jaxmbd.datasets.osim import OsimFunction

    rng = np.random.default_rng(n)
    x, y = np.sort(rng.uniform(-2, 2, n)), rng.normal(size=n)
    f = getattr(opensim, kind)()
    for a, v in zip(x, y):
        f.addPoint(float(a), float(v))
    t = np.linspace(x[0] - 0.5, x[-1] + 0.5, 41)  # inside and beyond the knots
    ref = [f.calcValue(opensim.Vector(1, float(v))) for v in t]
    ours = evaluate(OsimFunction(kind, MappingProxyType({"x": x, "y": y}), ""), t)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-13)


@needs_models
@pytest.mark.parametrize("model", ALL + ["../opensim-moco-2d/2D_gait.osim"])
def test_forward_kinematics_equals_opensim(opensim, model):
    path = os.path.join(MODELS, model)
    kin = ModelKinematics(read_osim(path))
    om = opensim.Model(path)
    state = om.initSystem()
    rng = np.random.default_rng(len(model))
    for _ in range(3):
        c = kin.default + rng.uniform(-0.4, 0.4, len(kin.coordinates))
        set_coordinates(om, state, kin.coordinates, c)
        ours = kin.transforms(c)
        for body in kin.bodies:
            x = om.getBodySet().get(body).getTransformInGround(state)
            r = np.array([[x.R().get(i, j) for j in range(3)] for i in range(3)])
            p = np.array([x.p().get(i) for i in range(3)])
            np.testing.assert_allclose(ours[body][0], r, atol=1e-12, err_msg=f"{model} {body} rotation")
            np.testing.assert_allclose(ours[body][1], p, atol=1e-6 if "v30000" in model else 1e-12, err_msg=f"{model} {body} origin")


@needs_models
@pytest.mark.parametrize("model", ALL)
def test_coordinates_and_motion_types_equal_opensim(opensim, model):
    path = os.path.join(MODELS, model)
    ours = read_osim(path).coordinates
    om = opensim.Model(path)
    om.initSystem()
    kinds = {1: "rotational", 2: "translational", 3: "coupled"}
    theirs = {c.getName(): kinds[c.getMotionType()] for c in (om.getCoordinateSet().get(i) for i in range(om.getCoordinateSet().getSize()))}
    assert {n: c.motion_type for n, c in ours.items()} == theirs


# malformed models: (id, edit of the gait10dof18musc 3.x file, line or None, substring of the element path, message)
def _edit(pattern, replacement, count=1):
    return lambda text: re.sub(pattern, replacement, text, count=count, flags=re.S)


BROKEN = [
    ("truncated", lambda text: text[: len(text) // 2], None, None, "not well-formed XML"),
    ("not-xml", lambda text: "Model\nmass 3\n", 1, None, "not well-formed XML"),
    ("empty", lambda text: "", 1, None, "empty file"),
    ("mass-not-a-number", _edit(r"<mass>[^<]*</mass>", "<mass>heavy</mass>", 2), None, "Body[pelvis]", "not a list of numbers"),
    ("mass-negative", _edit(r"<mass>[^<]*</mass>", "<mass>-3</mass>", 2), None, "Body[pelvis]", "negative"),
    ("mass-infinite", _edit(r"<mass>[^<]*</mass>", "<mass>1e999</mass>", 2), None, "Body[pelvis]", "not finite"),
    ("mass-huge", _edit(r"<mass>[^<]*</mass>", "<mass>1e308</mass>", 2), None, "Body[pelvis]", "value beyond +-1e+06"),
    ("mass-nan", _edit(r"<mass>[^<]*</mass>", "<mass>nan</mass>", 2), None, "Body[pelvis]", "not finite"),
    ("unknown-function", _edit(r"<SimmSpline>(.*?)</SimmSpline>", r"<GCVSpline>\1</GCVSpline>"), None, "TransformAxis[translation1]", "unsupported function <GCVSpline>"),
    ("unknown-joint", _edit(r"<PinJoint name=\"hip_r\">(.*?)</PinJoint>", r'<EllipsoidJoint name="hip_r">\1</EllipsoidJoint>'), None, "EllipsoidJoint[hip_r]", "not supported"),
    ("unknown-parent", _edit(r"<parent_body>pelvis</parent_body>", "<parent_body>pelvys</parent_body>"), None, "Joint", "pelvys"),
    ("spline-unsorted", _edit(r"<x>\s*([-\d.e]+)\s+([-\d.e]+)", r"<x> \2 \1"), None, "SimmSpline", "must increase"),
    ("axis-unknown-coordinate", _edit(r"<coordinates>knee_angle_r</coordinates>", "<coordinates>knee_r_angle</coordinates>"), None, "TransformAxis", "knee_r_angle"),
    ("length-in-mm", _edit(r"<length_units>meters</length_units>", "<length_units>mm</length_units>"), None, "Model", "length_units"),
]  # fmt: skip


@needs_models
@pytest.mark.parametrize("edit,line,path,message", [c[1:] for c in BROKEN], ids=[c[0] for c in BROKEN])
def test_malformed_model_is_refused_naming_file_line_and_element(tmp_path, edit, line, path, message):
    text = open(V3).read()
    broken = edit(text)
    assert broken != text or not text
    target = tmp_path / "broken.osim"
    target.write_text(broken)
    with pytest.raises(DataFormatError) as info:
        read_osim(target)
    err = info.value
    assert str(target) in str(err) and message in str(err), str(err)
    if line is not None:
        assert err.line == line
    elif path is not None:
        assert err.line is not None and path in (err.field or ""), str(err)


@needs_models
def test_a_model_whose_knee_lost_its_place_is_refused(tmp_path):
    """The silent failure of old readers: a knee centre at the hip (zero-length thigh)."""
    text = open(V3).read()
    knee = text.index('<CustomJoint name="knee_r">')
    start = text.index("<location_in_parent>", knee)
    end = text.index("</location_in_parent>", start)
    spline = text.index("<SimmSpline>", knee)
    text = text[:start] + "<location_in_parent>0 0 0" + text[end:]
    zeros = lambda m: "<y>" + " 0" * len(m.group(1).split()) + "</y>"
    text = text[:spline] + re.sub(r"<y>([^<]*)</y>", zeros, text[spline:], count=2)
    target = tmp_path / "kneeless.osim"
    target.write_text(text)
    with pytest.raises(PlausibilityError, match="thigh 'femur_r'.* 0.0"):
        check_segments(SagittalModel(read_osim(target)))


@needs_models
@pytest.mark.parametrize("model", ALL)
def test_joint_jacobian_equals_central_differences_of_the_whole_pose(model):
    """The Jacobian that moves only the bodies below each coordinate's joint equals central
    differences of every joint quantity over the whole model, column by column, and the rows it
    skips are the ones those differences leave at zero."""
    sag = SagittalModel(read_osim(os.path.join(MODELS, model)))
    c = sag.kinematics.default + np.random.default_rng(5).uniform(-0.4, 0.4, (6, len(sag.coordinates)))
    step = 1e-6
    whole = np.stack([(sag.pose(c + step * e)[0] - sag.pose(c - step * e)[0]) / (2 * step) for e in np.eye(len(sag.coordinates))], axis=-1)
    scale = np.abs(whole).max()
    np.testing.assert_allclose(sag.joint_jacobian(c, sag.coordinates), whole, rtol=0, atol=1e-8 * scale)
    index = [sag.coordinates.index(name) for name in sag.in_plane]
    np.testing.assert_allclose(sag.joint_jacobian(c), whole[..., index], rtol=0, atol=1e-8 * scale)
    for k, name in enumerate(sag.coordinates):
        moved = sag.kinematics.moved_by(k)
        still = [j for j, body in enumerate(sag.bodies) if body.name not in moved]
        assert np.all(whole[:, still, :, k] == 0.0), name
