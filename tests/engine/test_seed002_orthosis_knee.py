"""Seed 002 knee and orthosis: cruciate four-bar against closed-form geometry and the ligament
crossing, centrodes rolling without slip, actuator power against the rate of mechanical energy,
sit-to-stand loads against the hand calculation of section 5.2, the shipped model files, and
(slow) the example's stride study and its motion-deviation figure."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd.io import zoo_path
from jaxmbd.models import orthosis_knee as ok

from helpers import load_script, mechanical_energy_rate
# Newton to |Phi| < 1e-12 on positions of O(0.1 m): positions, angles and rates agree to this.
KIN_TOL = 1e-9
# Power balance: both sides from the same solution, exact up to the linear solves.
POWER_RTOL = 1e-8


def _load_example():
    return load_script("examples/seed002_orthosis_knee.py", "seed002_example")


@pytest.fixture(scope="module")
def example():
    return _load_example()


@pytest.fixture(scope="module")
def stride(example):
    return example.stride_knee_angle()


@pytest.fixture(scope="module")
def healthy(example, stride):
    t, theta = stride
    model = example.stride_models(t, theta)[0]
    return model, jaxmbd.kinematics(model, float(t[-1]), float(t[1] - t[0]))


@jax.jit
def _evaluate(function, t):
    """(f, f', f'') of a jaxmbd function at times t (n,)."""
    return jax.vmap(function)(t)


@jax.jit
def _residual(model):
    return jaxmbd.constraint_system(model, model.q0, jnp.zeros_like(model.q0), 0.0).phi


def _body_points(q, local):
    """Global positions (n, 2) of the body-fixed point `local` (2,) for states q (n, 3)."""
    c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
    return q[:, :2] + np.stack([c * local[0] - s * local[1], s * local[0] + c * local[1]], -1)


_energy_rate = mechanical_energy_rate


def _driver_power(model, sol, function):
    """Driver reaction times the rate of its driven distance f(t) (W)."""
    rate = _evaluate(function, jnp.asarray(sol.t))[1]
    return np.asarray(sol.driver_reactions[:, 0]) * np.asarray(rate)


def test_stride_is_a_real_gait_cycle(stride):
    t, theta = stride
    assert 1.0 < t[-1] < 1.4 and np.allclose(np.diff(t), 0.01)
    # swing peak and stance flexion of walking (marker-line angle, offset ~10 deg)
    assert 55 < np.degrees(theta.max()) < 75 and np.degrees(theta.min()) < 15


def test_healthy_knee_matches_closed_form_four_bar(healthy, stride):
    """Newton on the constraints vs circle intersections: the quadriceps-length spline through the
    closed-form lengths reproduces the measured flexion, tibia and patella at every sample."""
    (_, sol), (_, theta) = healthy, stride
    q = np.asarray(sol.q)
    np.testing.assert_allclose(ok.knee_flexion(q[:, 0]), theta, atol=KIN_TOL)
    for i in range(0, len(theta), 7):
        pose = ok.healthy_pose(ok.KNEE, theta[i])
        tibia_com = pose["R"] @ np.array([0.0, -ok.KNEE.condyle_radius - 0.5 * ok.KNEE.tibia_length]) + pose["d"]
        np.testing.assert_allclose(q[i, 0, :2], tibia_com, atol=KIN_TOL)
        np.testing.assert_allclose(q[i, 1, :2], pose["patella"], atol=KIN_TOL)


def test_instant_centre_is_the_crossing_of_the_cruciates(healthy, stride):
    """The velocity instant centre of the tibia (from the kinematic solution) lies on the ACL
    and on the PCL line of the solved posture, and equals ok.instant_centre's crossing point."""
    (_, sol), (_, theta) = healthy, stride
    q, qd = np.asarray(sol.q[:, 0]), np.asarray(sol.qd[:, 0])
    moving = np.abs(qd[:, 2]) > 0.05  # at the stride's turning points (omega = 0) it is undefined
    q, qd, theta = q[moving], qd[moving], theta[moving]
    assert moving.sum() > 0.9 * moving.size
    ic = ok.velocity_instant_centre(q, qd)
    ext = np.array([0.0, -ok.KNEE.condyle_radius - 0.5 * ok.KNEE.tibia_length])
    for femur, tibia in ((ok.KNEE.acl_femur, ok.KNEE.acl_tibia), (ok.KNEE.pcl_femur, ok.KNEE.pcl_tibia)):
        local = np.array([ext[1] - tibia[1], tibia[0] - ext[0]])  # tibia frame: x distal, y anterior
        on_tibia = _body_points(q, local)
        line = on_tibia - np.asarray(femur)
        off = (line[:, 0] * (ic - femur)[:, 1] - line[:, 1] * (ic - femur)[:, 0]) / np.linalg.norm(line, axis=1)
        np.testing.assert_allclose(off, 0.0, atol=KIN_TOL)
    np.testing.assert_allclose(ic, ok.instant_centre(ok.KNEE, theta), atol=KIN_TOL)
    # femoral rollback: the crossing moves posteriorly as the knee flexes
    order = np.argsort(theta)
    assert ic[order[-1], 0] < ic[order[0], 0] - 0.005


def test_centrodes_roll_without_slipping(example, healthy):
    """Fixed (femur) and moving (tibia) centrodes traced along the stride have equal arc length."""
    _, sol = healthy
    fixed, moving, _, _ = example.centrode_lengths(np.asarray(sol.q[:, 0]), np.asarray(sol.qd[:, 0]))
    assert fixed > 0.01
    assert abs(fixed - moving) < 1e-3 * fixed


def test_quadriceps_force_by_virtual_work(healthy, stride):
    """Inverse-dynamics quadriceps force times its lengthening rate = d(T + V)/dt (the joints do
    no work; gravity is the only other force)."""
    (model, sol), (t, theta) = healthy, stride
    spline = jaxmbd.Spline(t, ok.quadriceps_length(ok.KNEE, theta))
    power = _driver_power(model, sol, spline)
    np.testing.assert_allclose(power, _energy_rate(model, sol), atol=POWER_RTOL * np.max(np.abs(power)))
    assert np.max(np.abs(power)) > 1.0


@pytest.mark.parametrize("flexion", [0.0, 0.4, 1.0, 1.6])
def test_closed_form_assembly(flexion):
    """Both builders assemble on their constraints at any flexion (closed-form four-bar, patella
    and slider-crank), and the orthosis posture is a rotation about its hinge."""
    screw = jaxmbd.Constant(float(ok.screw_length(ok.ORTHOSIS, flexion)[0]))
    orthosis = ok.orthosis_knee(flexion=flexion, screw=screw)
    for model in (ok.healthy_knee(flexion=flexion, knee_angle=flexion), orthosis):
        np.testing.assert_allclose(np.asarray(_residual(model)), 0.0, atol=1e-14)
    q = np.asarray(orthosis.q0[0])
    ext = np.array([0.0, -ok.KNEE.condyle_radius - 0.5 * ok.KNEE.tibia_length])
    c, s = math.cos(-flexion), math.sin(-flexion)
    np.testing.assert_allclose(q, [c * ext[0] - s * ext[1], s * ext[0] + c * ext[1], -math.pi / 2 - flexion], atol=1e-15)


def test_sit_to_stand_hand_calculation(example):
    """Section 5.2: each leg lifts half the body weight less the legs, centre of gravity 200 mm
    from the knee axis: M = m g d; the screw then carries M / (dL/dtheta) (virtual work)."""
    out = example.sit_to_stand(body_mass=70.0)
    load = 0.5 * 70.0 * (1 - 2 * (0.100 + 0.0465 + 0.0145))
    torque = load * 9.81 * 0.2
    np.testing.assert_allclose([out["load_mass_kg"], out["knee_torque_Nm"]], [load, torque], rtol=1e-12)
    assert 45.0 < torque < 48.0
    h = 1e-6
    lever = (ok.screw_length(ok.ORTHOSIS, math.pi / 2 + h)[0] - ok.screw_length(ok.ORTHOSIS, math.pi / 2 - h)[0]) / (2 * h)
    np.testing.assert_allclose(out["screw_force_N"], -torque / lever, rtol=1e-7)


@pytest.mark.parametrize("name, build", [("healthy-knee", ok.healthy_knee), ("orthosis-knee", ok.orthosis_knee)])
def test_shipped_file_is_the_default_builder(name, build):
    path = zoo_path(name)
    model = jaxmbd.load_model(path)
    leaves_a, tree_a = jax.tree_util.tree_flatten(model)
    leaves_b, tree_b = jax.tree_util.tree_flatten(build())
    assert tree_a == tree_b
    for a, b in zip(leaves_a, leaves_b):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    body = "".join(line for line in path.read_text().splitlines(True) if not line.startswith("#"))
    assert jaxmbd.dump_model(model, name=name) == body


def test_flexion_functions_keep_their_kind():
    for f in (jaxmbd.Constant(0.3), jaxmbd.Linear(0.1, 2.0), ok.DEFAULT_FLEXION, jaxmbd.Spline([0.0, 1.0, 2.0], [0.0, 0.5, 0.2])):
        g = ok.flexion_to_tibia_angle(f)
        assert type(g) is type(f)
        t = jnp.array([0.0, 0.7, 1.5])
        (gf, gd, gdd), (ff, fd, fdd) = _evaluate(g, t), _evaluate(f, t)
        np.testing.assert_allclose(np.asarray([gf, gd, gdd]), np.asarray([-math.pi / 2 - ff, -fd, -fdd]), atol=1e-15)
    with pytest.raises(TypeError, match="Constant, Linear, Sine or Spline"):
        ok.flexion_to_tibia_angle(object())


# The orthosis kinematics and the example's study compile a 15-coordinate model (~25 s of CPU).
@pytest.mark.slow
def test_example_study_and_motion_deviation(example, stride, tmp_path, capsys):
    """The example's numbers: the orthosis realises the measured flexion (closed-form
    slider-crank), its screw force balances the energy rate, and the motion deviation it prints
    equals the closed-form one (healthy four-bar vs rotation about the hinge) and is <= 15 %."""
    numbers = example.main(["--out", str(tmp_path)])
    printed = json.loads(capsys.readouterr().out)
    assert printed["motion_deviation"] == numbers["motion_deviation"]
    for png in ("stride_forces", "instant_centre", "deviation", "sit_to_stand"):
        assert (tmp_path / f"{png}.png").stat().st_size > 1000
    t, theta = stride
    model = example.stride_models(t, theta)[1]
    sol = jaxmbd.kinematics(model, float(t[-1]), 0.01)
    np.testing.assert_allclose(ok.knee_flexion(np.asarray(sol.q[:, 0])), theta, atol=KIN_TOL)
    power = _driver_power(model, sol, jaxmbd.Spline(t, ok.screw_length(ok.ORTHOSIS, theta)[0]))
    np.testing.assert_allclose(power, _energy_rate(model, sol), atol=POWER_RTOL * np.max(np.abs(power)))
    screw = np.asarray(sol.driver_reactions[:, 0])
    np.testing.assert_allclose([screw.min(), screw.max()], numbers["screw_force_N"], rtol=1e-12)
    # deviation from closed forms: ankle on the four-bar tibia vs on the tibia turned about the hinge
    g, o = ok.KNEE, ok.ORTHOSIS
    ankle = g.ankle
    healthy = np.array([ok.healthy_pose(g, th)["R"] @ ankle + ok.healthy_pose(g, th)["d"] for th in theta])
    hinge = np.asarray(o.hinge)
    turned = np.array([hinge + np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]]) @ (ankle - hinge) for th in theta])
    deviation = np.max(np.linalg.norm(turned - healthy, axis=1)) / np.max(np.linalg.norm(healthy - healthy[0], axis=1))
    np.testing.assert_allclose(numbers["motion_deviation"], deviation, rtol=1e-8)
    assert 0.0 < deviation <= 0.15
