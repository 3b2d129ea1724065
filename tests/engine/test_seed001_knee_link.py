"""Seed 001 knee link model: dead points of each input against closed-form four-bar geometry,
positions against the closed-form posture, the fall under weight (energy conserved), the
spring-damper-actuator run (shrinks, recovers, energy balance), inverse-dynamics driver torque
against the energy rate, and the model files."""

import math

import jax
import numpy as np
import pytest
from helpers import wrap

import jaxmbd
from jaxmbd.io import load_model, zoo_path
from jaxmbd.models import knee_link as kl

L1, L2, L3, L4, L5, L6 = kl.LENGTHS
OMEGA = 1.0  # rad/s of the input angle
STEP = math.radians(0.05)  # input increment per kinematic step (rad)
DT = STEP / OMEGA
# A dead point must be found within this of the closed-form prediction (the 0.5 deg).
DEAD_TOL = math.radians(0.5)
# Newton to |Phi| < 1e-12 on links of 1.4 - 19 cm: positions match the closed form to this (m, rad).
POS_TOL = 1e-10
TH4_0 = kl.THETA4_EXTENDED  # theta4 driver: from the extended knee, bending (decreasing)
TH4_0_L6 = math.radians(70.0)  # L6 driver: from a bent knee, theta6 decreasing extends it
SPAN = math.radians(27.0)  # input sweep of the theta4 runs: one step count, one compilation


def d_point(q):
    """Point d (ns, 2) m: the minus end of L4 (body index 3)."""
    return q[:, 3, :2] - 0.5 * L4 * np.stack([np.cos(q[:, 3, 2]), np.sin(q[:, 3, 2])], -1)


def line_angle(a, b):
    """Angle (rad, in [0, pi/2]) between two lines of directions a and b (rad)."""
    x = np.abs(wrap(np.asarray(a) - np.asarray(b)))
    return np.minimum(x, np.pi - x)


def run(driver, theta4_0, omega, span=SPAN):
    """Kinematics of the `driver`-driven model over an input sweep of `span` rad (runs past a
    dead point fail there and hold the last converged posture)."""
    model = kl.knee_link(driver=driver, omega=omega, theta4_0=theta4_0)
    nsteps = round(span / STEP)
    return model, jaxmbd.kinematics(model, nsteps * DT, DT, throw=False)


@pytest.fixture(scope="module")
def theta4_lock():
    predicted = kl.dead_point("theta4", start=TH4_0, direction=-1)
    assert TH4_0 - predicted < SPAN - math.radians(1.0)
    model, sol = run("theta4", TH4_0, OMEGA)
    return model, sol, predicted


@pytest.fixture(scope="module")
def theta6_lock():
    theta6_0 = kl.posture(TH4_0_L6)["theta6"]
    predicted = kl.dead_point("theta6", start=TH4_0_L6, direction=-1)
    model, sol = run("theta6", TH4_0_L6, OMEGA, theta6_0 - predicted + math.radians(1.0))
    return model, sol, predicted, theta6_0


def check_dead_point(model, sol, input_angle, predicted):
    """Newton stops within DEAD_TOL past the prediction, and sigma_min of the driven Jacobian
    collapses there: sigma_min^2 is linear in the input near a fold, so its zero, extrapolated
    from the last converged steps, is the detected dead point."""
    t = np.asarray(sol.t)
    assert int(sol.status) in (jaxmbd.RESULTS.newton_failed, jaxmbd.RESULTS.singular_jacobian)
    t_fail = float(sol.t_fail)
    assert abs(input_angle(t_fail) - predicted) < DEAD_TOL
    ok = t < t_fail
    smin = np.asarray(jaxmbd.singularity(model, sol)["sigma_min"])[ok]
    assert smin[-1] < 0.1 * smin[0]
    x, y = input_angle(t[ok])[-10:], smin[-10:] ** 2
    slope, intercept = np.polyfit(x, y, 1)
    assert abs(-intercept / slope - predicted) < DEAD_TOL
    return np.asarray(sol.q)[ok]


def test_dead_point_theta4_input_is_L3_parallel_L6(theta4_lock):
    model, sol, predicted = theta4_lock
    assert math.degrees(predicted) == pytest.approx(65.008, abs=1e-3)  # cos(theta4) = 556/1316
    q = check_dead_point(model, sol, lambda t: TH4_0 - OMEGA * np.asarray(t), predicted)
    # the closed-form posture at the prediction has L3 and L6 aligned (anti-parallel) ...
    p = kl.posture(predicted + 1e-9)
    assert line_angle(p["theta3"], p["theta6"]) < 1e-3
    # ... and the engine's last converged posture approaches that alignment, L3-L5 stays far off it
    assert line_angle(q[-1, 2, 2], q[-1, 5, 2]) < line_angle(q[0, 2, 2], q[0, 5, 2]) / 5
    assert line_angle(q[-1, 2, 2], q[-1, 4, 2]) > math.radians(30)


def test_dead_point_theta6_input_is_L3_L5_collinear(theta6_lock):
    model, sol, predicted, theta6_0 = theta6_lock
    q = check_dead_point(model, sol, lambda t: theta6_0 - OMEGA * np.asarray(t), predicted)
    # the paper's fig. 7 posture: L3 and L5 in one straight line. Found here by a grid search of
    # the closed-form postures, independently of dead_point's law of cosines.
    grid = np.radians(np.arange(70.0, 130.0, 0.001))
    postures = [kl.posture(th) for th in grid]
    i = int(np.argmin([line_angle(p["theta3"], p["theta5"]) for p in postures]))
    assert abs(wrap(postures[i]["theta6"] - predicted)) < math.radians(0.01)
    assert line_angle(q[-1, 2, 2], q[-1, 4, 2]) < math.radians(5)
    assert line_angle(q[-1, 2, 2], q[-1, 5, 2]) > math.radians(30)


def test_positions_match_closed_form_posture(theta4_lock):
    """Every body centre of the theta4-driven run against the closed-form four-bar solution."""
    _, sol, _ = theta4_lock
    ok = np.asarray(sol.t) < float(sol.t_fail)
    q = np.asarray(sol.q)[ok]
    ends = (("O", "r1"), ("r1", "r2"), ("r4", "r2"), ("d", "r3"), ("r3", "r4"), ("r3", "r1"))
    for i in range(0, len(q), 25):
        p = kl.posture(TH4_0 - OMEGA * float(sol.t[i]))
        centres = np.array([0.5 * (p[a] + p[b]) for a, b in ends])
        angles = np.array([p[f"theta{k + 1}"] for k in range(6)])
        np.testing.assert_allclose(q[i, :, :2], centres, rtol=0, atol=POS_TOL)
        np.testing.assert_allclose(wrap(q[i, :, 2] - angles), 0.0, rtol=0, atol=POS_TOL)


def test_driver_torque_is_the_energy_rate(theta4_lock):
    """Inverse dynamics of the bending motion: driver power tau * dtheta4/dt equals
    d(kinetic + potential)/dt = sum m v.a + J w alpha - m g.v (constraints do no work)."""
    model, sol, predicted = theta4_lock
    ok = np.asarray(sol.t) < (TH4_0 - predicted - math.radians(3.0)) / OMEGA  # stop 3 deg before the lock
    qd, qdd = np.asarray(sol.qd)[ok], np.asarray(sol.qdd)[ok]
    m, j, g = (np.asarray(x) for x in (model.mass, model.inertia, model.gravity))
    rate = np.sum(m * np.sum(qd[..., :2] * qdd[..., :2], -1) + j * qd[..., 2] * qdd[..., 2] - m * (qd[..., :2] @ g), -1)
    tau = np.asarray(sol.driver_reactions)[ok, 0]
    scale = np.max(np.abs(rate))
    assert scale > 0.1  # W: a real load, mostly lifting the 9 kg linkage
    np.testing.assert_allclose(tau * -OMEGA, rate, rtol=0, atol=1e-9 * scale)


def test_theta4_input_passes_the_L3_L5_posture():
    """Which links align at a lock depends on the input: the theta4 driver extends the knee
    through the L3-L5 collinear posture without a singularity, while the Jacobian driven by the
    angle of L6 is singular exactly there (its sigma_min, evaluated along the same motion, dips
    to zero at the closed-form theta6 dead point)."""
    model, sol = run("theta4", TH4_0, -OMEGA)
    assert bool(sol.ok)
    q = np.asarray(sol.q)
    collinear = line_angle(q[:, 2, 2], q[:, 4, 2])
    i = int(np.argmin(collinear))
    assert collinear[i] < math.radians(0.5) and 0 < i < len(q) - 1
    smin = np.asarray(jaxmbd.singularity(model, sol)["sigma_min"])
    assert smin[i] > 0.5 * smin[0]
    smin6 = np.asarray(jaxmbd.singularity(kl.knee_link(driver="theta6", theta4_0=TH4_0), sol)["sigma_min"])
    k = int(np.argmin(smin6))
    assert smin6[k] < 0.05 * np.max(smin6)
    predicted = kl.dead_point("theta6", start=TH4_0, direction=-1)
    assert abs(wrap(q[k, 5, 2] - predicted)) < DEAD_TOL


@pytest.fixture(scope="module")
def kinetic_runs():
    """Sec. 3.2: the linkage under its weight from rest, 2.5 s (T_unit = 1000 dt, dt = 2.5 ms,
    Runge-Kutta-Gill), without support (the spring-damper with zero constants) and with eq. 17-20."""
    out = {}
    for name, kw in (("unsupported", {"k": 0.0, "c": 0.0, "fa": 0.0}), ("spring", {})):
        model = kl.knee_link_kinetic(spring=True, **kw)
        sol = jaxmbd.simulate(model, 2.5, 0.0025, solver=jaxmbd.Gill())
        l = np.linalg.norm(d_point(np.asarray(sol.q)) - [0.0, 1.5 * L1], axis=1)
        out[name] = model, sol, jaxmbd.energy(model, sol), l
    return out


def test_falls_under_weight_conserving_energy(kinetic_runs):
    _, sol, e, l = kinetic_runs["unsupported"]
    gravity = np.asarray(e["gravity"])
    # falls: the knee flexes (d towards r1) and the potential energy drops, turned into motion
    assert l[0] - np.min(l[:200]) > 0.05
    drop = gravity[0] - np.min(gravity[:200])
    assert drop > 0.5  # J
    np.testing.assert_allclose(np.asarray(e["total"]) - float(e["total"][0]), 0.0, atol=1e-6 * drop)
    assert float(np.max(sol.position_violation)) < 1e-8


def test_spring_damper_shrinks_then_recovers(kinetic_runs):
    _, _, e, l = kinetic_runs["spring"]
    _, _, _, l_free = kinetic_runs["unsupported"]
    i = int(np.argmax(np.diff(l) > 0))  # end of the first shrinking stage
    assert np.all(np.diff(l[: i + 1]) <= 0) and l[0] - l[i] > 0.08  # fig. 9: shrinks by > 8 cm
    assert l[i] < np.min(l_free) - 0.01  # the actuator (fa = -10 N) pulls d towards r1
    recovered = np.max(l[i : i + 300])
    assert recovered - l[i] > 0.8 * (l[0] - l[i])  # fig. 10: recovers most of it
    # energy balance: the change of kinetic + potential + elastic energy is the work of the
    # damper and the actuator
    work = np.max(np.abs(np.asarray(e["work"])))
    assert work > 0.5  # J
    np.testing.assert_allclose(np.asarray(e["balance"]), 0.0, atol=1e-5 * work)


@pytest.mark.parametrize("name, build", [("knee-link", kl.knee_link), ("knee-link-spring", lambda: kl.knee_link_kinetic(spring=True))])
def test_model_files_load_to_the_builders(name, build):
    shipped, built = load_model(zoo_path(name)), build()
    assert jax.tree_util.tree_structure(shipped) == jax.tree_util.tree_structure(built)
    for a, b in zip(jax.tree_util.tree_leaves(shipped), jax.tree_util.tree_leaves(built)):
        np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)
    assert zoo_path(name).read_text() == kl.zoo_files()[name]


def test_inverse_dynamics_torque_reproduces_the_bending(theta4_lock):
    """Forward against inverse dynamics: the driver torque of the bending motion, applied as a
    load on the free (one-dof) linkage from the same initial state, reproduces theta4 = pi/2 - w t."""
    _, sol, predicted = theta4_lock
    t = np.asarray(sol.t)
    n = int(np.sum(t < (TH4_0 - predicted - math.radians(5.0)) / OMEGA))
    torque = jaxmbd.Spline(t[:n], np.asarray(sol.driver_reactions)[:n, 0])
    model = kl.knee_link_kinetic(theta4_0=TH4_0, torque=torque)
    free = jaxmbd.simulate(model, (n - 1) * DT, DT, state0=jaxmbd.State(sol.q[0], sol.qd[0]))
    np.testing.assert_allclose(np.asarray(free.q[:, 3, 2]), TH4_0 - OMEGA * t[:n], rtol=0, atol=1e-7)
    np.testing.assert_allclose(np.asarray(free.q), np.asarray(sol.q)[:n], rtol=0, atol=1e-7)


def test_eq16_height_driver_against_closed_form():
    """Driver (b), eq. 16 over one T_unit = 2000 dt (dt = 0.025 s, p in cm): the coupler angle
    at each time against the closed-form posture that puts d at d_y(t)."""
    model = kl.knee_link(driver="d")
    sol = jaxmbd.kinematics(model, 50.0, 0.025)
    q = np.asarray(sol.q)
    for i in range(0, len(q), 100):
        d_y = kl.eq16_height(float(sol.t[i]), 3.0, 2.0, 50.0)
        assert d_point(q[i : i + 1])[0, 1] == pytest.approx(d_y, abs=POS_TOL)
        assert q[i, 3, 2] == pytest.approx(kl.theta4_for_height(d_y), abs=POS_TOL)
