"""Seed 000's slider-driven prosthetic knee (jaxmbd.models.slider_knee) against independent truth:
the closed-form slider-crank geometry of the linkage (law of cosines), forward dynamics driven by
the inverse-dynamics actuator force against the kinematic analysis, and the actuator's work
against the change of mechanical energy."""

import math
import os
import subprocess
import sys

import jax
import numpy as np
import pytest
from scipy.integrate import cumulative_simpson

import jaxmbd
from jaxmbd.io import zoo_path
from jaxmbd.models import slider_knee as sk

from helpers.paths import ROOT

T1, DT = 6.0, 1e-3  # one drive cycle (2 pi / omega), table 1's step
OMEGA = math.pi / 3
# Newton to |Phi| < 1e-12 on O(0.1 m) links: angles and rates agree with the closed form to this.
KIN_TOL = 1e-9
# Gill at dt = 1e-3 over 6 s, forced by a cubic spline (knots every 10 ms) of the ID force:
# measured 8e-11 rad and 3e-9 N.
FORWARD_ANGLE_TOL, FORWARD_FORCE_TOL = 1e-8, 1e-6
# Simpson's rule at dt = 1e-3 on a smooth power: measured 3e-13 J of a 1.9 J swing.
WORK_TOL = 1e-9
# The forward run saved every 10 ms: Simpson at h = 1e-2 (measured below 1e-9 J).
FORWARD_WORK_TOL = 1e-7

# The linkage geometry of the default design, and a variant: lever pin below the knee, flexed
# start, on a tilted thigh (THIGH_TILT, rad from +x, hip -> knee).
DEFAULTS = dict(guide_offset=0.04, lever=(0.0, 0.04), link_length=0.08, knee_angle0=0.0, housing_length=0.08)
VARIANT = dict(DEFAULTS, guide_offset=0.045, lever=(0.01, 0.035), link_length=0.075, knee_angle0=0.1)
THIGH_TILT = -1.3
GEOMETRY = {"default": DEFAULTS, "variant": VARIANT}


def knee_closed_form(s, guide_offset, lever, link_length, knee_angle0, housing_length):
    """Knee flexion (rad) for the stock at offset s (m) along the housing axis, from triangle
    K (knee), B (stock pin on the guide line), C (lever pin): |KC| = r, |BC| = link, law of cosines.
    Frame: x forwards, y up the thigh, K at the origin; flexion turns KC clockwise."""
    down, ahead = lever
    r, beta0 = math.hypot(ahead, down), math.atan2(-down, ahead)
    c0 = r * np.array([math.cos(beta0 - knee_angle0), math.sin(beta0 - knee_angle0)])
    b0 = c0[1] + math.sqrt(link_length**2 - (guide_offset - c0[0]) ** 2)  # pin height at t = 0
    by = b0 - (s + housing_length / 4)  # f(0) = -l8/4; +s moves the stock towards the knee
    rho = np.hypot(guide_offset, by)
    gamma = np.arccos((rho**2 + r**2 - link_length**2) / (2 * rho * r))
    return beta0 - (np.arctan2(by, guide_offset) - gamma)


def stroke(t, housing_length=0.08):
    """Eq. 2: f(t) = -(l8/4) cos(omega t) (m)."""
    return -housing_length / 4 * np.cos(OMEGA * np.asarray(t))


@pytest.fixture(scope="module")
def runs():
    """Kinematic analysis (Newton, then inverse dynamics) of both designs over one drive cycle."""
    models = {"default": sk.slider_knee(), "variant": sk.slider_knee(**VARIANT, thigh_angle=THIGH_TILT)}
    return {name: (m, jaxmbd.kinematics(m, T1, DT)) for name, m in models.items()}


@pytest.fixture(scope="module")
def forward(runs):
    """The default design with the eq. 2 driver replaced by a translational joint and the
    ID axial force as an applied actuator force (stock) and its reaction (housing), Gill."""
    model, kin = runs["default"]
    t, force = np.asarray(kin.t), np.asarray(kin.driver_reactions[:, 0])
    phi = float(model.q0[sk.HOUSING, 2])  # the housing is fixed: its axis is constant
    axis = np.array([math.cos(phi), math.sin(phi)])
    knots = slice(None, None, 10)
    spline = lambda sign, i: jaxmbd.Spline(t[knots], sign * force[knots] * axis[i])
    free = (
        sk.slider_knee_builder(driven=False)
        .applied_load("stock", fx=spline(1, 0), fy=spline(1, 1), name="actuator")
        .applied_load("housing", fx=spline(-1, 0), fy=spline(-1, 1), name="actuator-reaction")
        .build()
    )
    return free, jaxmbd.simulate(free, T1, DT, solver=jaxmbd.Gill(), save_every=10), axis


@jax.jit
def initial_residual(model):
    return jaxmbd.constraint_system(model, model.q0, model.qd0, 0.0).phi


def test_structure_and_consistent_initial_state():
    model = sk.slider_knee()
    assert (model.nbody, model.nconstraints, model.ndof) == (5, 15, 0)
    assert model.body_names == sk.BODIES
    assert float(model.alpha) == 0.8 and float(model.beta) == 35.0
    variants = [
        {},
        dict(VARIANT, thigh_angle=THIGH_TILT),
        dict(driven=False),
        dict(thigh_motion=jaxmbd.Sine(amplitude=0.3, omega=2.0, offset=-1.4)),
        dict(thigh_motion=jaxmbd.Sine(amplitude=0.3, omega=2.0, offset=-1.4), driven=False),
    ]
    for params in variants:
        m = sk.slider_knee(**params)
        assert m.ndof == (0 if params.get("driven", True) else 1)
        assert float(np.max(np.abs(initial_residual(m)))) < 1e-15, params
        np.testing.assert_allclose(sk.knee_angle(m.q0), params.get("knee_angle0", 0.0), atol=1e-15)
        np.testing.assert_allclose(sk.slider_displacement(m.q0), -0.08 / 4, atol=1e-15)


def test_unreachable_link_is_reported():
    with pytest.raises(jaxmbd.ModelError, match="patella link"):
        sk.slider_knee(link_length=0.02, guide_offset=0.1)


def test_shipped_file_loads_identically():
    model = sk.slider_knee()
    for other in (jaxmbd.load_model(zoo_path("slider-knee")), jaxmbd.loads_model(jaxmbd.dump_model(model))):
        leaves_a, tree_a = jax.tree_util.tree_flatten(model)
        leaves_b, tree_b = jax.tree_util.tree_flatten(other)
        assert tree_a == tree_b
        for x, y in zip(leaves_a, leaves_b):
            assert np.asarray(x).dtype == np.asarray(y).dtype
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("design", ["default", "variant"])
def test_knee_angle_against_closed_form_linkage(runs, design):
    _, sol = runs[design]
    p = GEOMETRY[design]
    t, q, qd = (np.asarray(x) for x in (sol.t, sol.q, sol.qd))
    assert bool(sol.ok)
    # the stock follows eq. 2 along the housing axis, which stays parallel to the thigh
    rel = q[:, sk.STOCK, :2] - q[:, sk.HOUSING, :2]
    phi = q[:, sk.HOUSING, 2]
    np.testing.assert_allclose(rel[:, 0] * np.cos(phi) + rel[:, 1] * np.sin(phi), stroke(t), atol=1e-12)
    np.testing.assert_allclose(q[:, sk.HOUSING, 2], q[:, sk.THIGH, 2], atol=1e-12)
    knee = q[:, sk.THIGH, 2] - q[:, sk.SHANK, 2]
    closed = knee_closed_form(stroke(t), **p)
    np.testing.assert_allclose(knee, closed, rtol=0, atol=KIN_TOL)
    # velocity analysis: knee rate = (d theta / d s) f'(t), slope by central differences of the closed form
    h = 1e-7
    slope = (knee_closed_form(stroke(t) + h, **p) - knee_closed_form(stroke(t) - h, **p)) / (2 * h)
    f_dot = 0.08 / 4 * OMEGA * np.sin(OMEGA * t)
    np.testing.assert_allclose(qd[:, sk.THIGH, 2] - qd[:, sk.SHANK, 2], slope * f_dot, rtol=0, atol=1e-7)
    # fig. 2 is nonlinear: d theta / d s grows by over a quarter across the stroke
    assert np.ptp(np.degrees(knee)) > 55
    assert slope.max() / slope.min() > 1.25


def test_default_design_numbers(runs):
    """The default design's stroke of 40 mm flexes the knee from 0 to 65.7 deg; at extension the
    patella link is vertical over the lever, so d s / d theta = lever arm = 40 mm/rad."""
    _, sol = runs["default"]
    knee = np.asarray(sol.q[:, sk.THIGH, 2] - sol.q[:, sk.SHANK, 2])
    assert np.degrees(knee.max()) == pytest.approx(65.7048, abs=1e-3)
    p = DEFAULTS
    h = 1e-7
    s0 = -0.02
    ds_dtheta = 2 * h / (knee_closed_form(s0 + h, **p) - knee_closed_form(s0 - h, **p))
    assert ds_dtheta == pytest.approx(0.04, rel=1e-6)


def test_forward_dynamics_with_id_force_reproduces_kinematics(runs, forward):
    _, kin = runs["default"]
    free, fw, axis = forward
    assert free.ndof == 1 and bool(fw.ok)
    qk, qf = np.asarray(kin.q[::10]), np.asarray(fw.q)
    np.testing.assert_allclose(sk.knee_angle(qf), sk.knee_angle(qk), rtol=0, atol=FORWARD_ANGLE_TOL)
    np.testing.assert_allclose(sk.slider_displacement(qf), stroke(fw.t), rtol=0, atol=FORWARD_ANGLE_TOL * 0.1)
    # the joints the two models share carry the same forces (forward lambda vs inverse dynamics)
    for name in ("knee", "lever-pin", "stock-pin", "mount"):
        a = np.asarray(fw.reactions[:, fw.reaction_names.index(name)])
        b = np.asarray(kin.reactions[::10, kin.reaction_names.index(name)])
        np.testing.assert_allclose(a, b, rtol=0, atol=FORWARD_FORCE_TOL, err_msg=name)
    # the housing's push on the stock: guide (relative angle) + eq. 2 driver against the
    # translational joint + the applied actuator force
    driven = sum(np.asarray(kin.reactions[::10, kin.reaction_names.index(n), 1]) for n in ("guide", "drive"))
    force = np.asarray(kin.driver_reactions[::10, 0])
    free_total = np.asarray(fw.reactions[:, fw.reaction_names.index("guide"), 1])
    free_total = free_total + np.stack([force * axis[0], force * axis[1], 0 * force], -1)
    np.testing.assert_allclose(free_total, driven, rtol=0, atol=FORWARD_FORCE_TOL)
    assert np.abs(driven).max() > 50  # forces of the order of 100 N: the check is not trivial


def mechanical_energy_change(model, sol):
    e = jaxmbd.energy(model, sol)
    total = np.asarray(e["kinetic"] + e["gravity"])
    return total - total[0]


def actuator_work(t, force, qd, axis_angle):
    """Integral of the axial force times the stock's velocity along the (fixed) housing axis (J)."""
    v = qd[:, sk.STOCK, 0] * np.cos(axis_angle) + qd[:, sk.STOCK, 1] * np.sin(axis_angle)
    return cumulative_simpson(force * v, x=t, initial=0.0)


def test_actuator_work_equals_mechanical_energy_change(runs, forward):
    model, kin = runs["default"]
    t, qd, phi = np.asarray(kin.t), np.asarray(kin.qd), float(model.q0[sk.HOUSING, 2])
    work = actuator_work(t, np.asarray(kin.driver_reactions[:, 0]), qd, phi)
    change = mechanical_energy_change(model, kin)
    assert np.ptp(change) > 1.5  # lifting the shank by ~ 0.13 m
    np.testing.assert_allclose(work[::2], change[::2], rtol=0, atol=WORK_TOL)  # Simpson: even samples
    # forward run: the spline actuator's work against its energy change
    free, fw, _ = forward
    force = np.asarray(kin.driver_reactions[::10, 0])  # the knots of the applied spline
    work_fw = actuator_work(np.asarray(fw.t), force, np.asarray(fw.qd), phi)
    np.testing.assert_allclose(work_fw[::2], mechanical_energy_change(free, fw)[::2], rtol=0, atol=FORWARD_WORK_TOL)


@pytest.mark.slow
def test_example_writes_figures(tmp_path):
    script = os.path.join(ROOT, "examples", "seed000_slider_knee.py")
    command = [sys.executable, script, "--out", str(tmp_path)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    for name in ("fig2_slider_vs_knee", "fig3_slider_xy", "fig4_slider_axis", "mechanism"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    assert '"max_work_minus_energy_change_J"' in done.stdout
