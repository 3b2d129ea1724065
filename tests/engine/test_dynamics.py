"""Forward dynamics against independent truth: the minimal-coordinate double pendulum
(scipy DOP853), convergence order, energy conservation and balance, coordinate projection,
the exact compound-pendulum period and Newton-Euler joint forces."""

import math

import diffrax
import numpy as np
import pytest
from scipy.integrate import simpson

import jaxmbd
from helpers import rod_inertia
from helpers.references import double_pendulum_reference, double_pendulum_terms, simple_pendulum_period

L1, M1, L2, M2, G = 1.0, 1.0, 0.7, 0.5, 9.81
T_END, DT = 3.0, 1e-3
# The required accuracy of fixed-step RK4 / Gill at dt = 1e-3 over 3 s (measured ~8e-10 / 6e-10).
ANGLE_TOL = 2e-9
# Adaptive dopri8 at rtol = atol = 1e-11 over 1 s (measured ~1e-10).
DIFFRAX_TOL = 1e-8
# Energy scale (J): potential drop from horizontal to hanging, g (m1 l1/2 + m2 (l1 + l2/2)).
E_SCALE = G * (0.5 * M1 * L1 + M2 * (L1 + 0.5 * L2))
# Energy drift of a conservative run relative to E_SCALE (RK4 error ~1e-9 in the angles).
DRIFT_TOL = 1e-8
# Joint forces (N, O(10)) from angles accurate to ~1e-9 rad.
FORCE_TOL = 1e-6


@pytest.fixture(scope="module")
def model():
    return jaxmbd.models.double_pendulum(l1=L1, m1=M1, l2=L2, m2=M2, gravity=G)


# The fixed-step integrators, with the four stages unrolled and with the last three in a loop.
FIXED_STEP = {
    "rk4": jaxmbd.RK4(),
    "gill": jaxmbd.Gill(),
    "rk4-stage-loop": jaxmbd.RK4(stage_loop=True),
    "gill-stage-loop": jaxmbd.Gill(stage_loop=True),
}


@pytest.fixture(scope="module")
def runs(model):
    """The 3 s release from rest, horizontal, with the fixed-step integrators (saved every 10 ms)."""
    return {name: jaxmbd.simulate(model, T_END, DT, solver=solver, save_every=10) for name, solver in FIXED_STEP.items()}


def reference(t):
    return double_pendulum_reference(np.asarray(t), l1=L1, m1=M1, l2=L2, m2=M2, g=G)


def angle_error(sol):
    ref = reference(sol.t)
    return max(np.max(np.abs(sol.q[:, 0, 2] - ref["theta1"])), np.max(np.abs(sol.q[:, 1, 2] - ref["theta2"])))


@pytest.mark.parametrize("integrator", list(FIXED_STEP))
def test_double_pendulum_matches_reference(runs, integrator):
    sol = runs[integrator]
    assert sol.t[-1] == pytest.approx(T_END) and bool(sol.ok)
    assert angle_error(sol) <= ANGLE_TOL
    ref = reference(sol.t)
    # centres of mass too (positions are the Cartesian coordinates themselves)
    xy = np.stack([ref["x1"], ref["y1"], ref["x2"], ref["y2"]], -1)
    np.testing.assert_allclose(np.asarray(sol.q[:, :, :2]).reshape(-1, 4), xy, rtol=0, atol=ANGLE_TOL * 1.4)
    np.testing.assert_allclose(sol.qd[:, 0, 2], ref["omega1"], rtol=0, atol=20 * ANGLE_TOL)
    np.testing.assert_allclose(sol.qd[:, 1, 2], ref["omega2"], rtol=0, atol=20 * ANGLE_TOL)
    # a chaotic-looking, large motion: the check is not trivial
    assert np.ptp(ref["theta2"]) > 3.0


@pytest.mark.parametrize("method", ["rk4", "gill"])
def test_stage_loop_is_the_unrolled_method_to_rounding(model, method):
    """Both forms read the method's one table (`STAGES`, `SIXTHS`): the same run to rounding."""
    unrolled, looped = (jaxmbd.simulate(model, 0.5, DT, solver=FIXED_STEP[name]) for name in (method, f"{method}-stage-loop"))
    for field in ("q", "qd", "qdd", "lam"):
        a, b = np.asarray(getattr(looped, field)), np.asarray(getattr(unrolled, field))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.max(np.abs(b)), err_msg=field)


@pytest.mark.parametrize("integrator", list(FIXED_STEP))
def test_convergence_order(model, integrator):
    """Halving dt divides the error by ~2^4 = 16 (a short run in the asymptotic regime)."""
    errors = [angle_error(jaxmbd.simulate(model, 0.6, dt, solver=FIXED_STEP[integrator], save_every=round(0.2 / dt)))
              for dt in (0.01, 0.005)]
    order = math.log2(errors[0] / errors[1])
    assert 3.8 < order < 4.2, (errors, order)


def test_diffrax_dopri8_matches_reference(model):
    sol = jaxmbd.simulate(model, 1.0, 1e-2, solver=jaxmbd.Adaptive(diffrax.Dopri8(), rtol=1e-11, atol=1e-11))
    assert bool(sol.ok) and sol.t.shape == (101,)
    assert angle_error(sol) <= DIFFRAX_TOL


@pytest.mark.slow  # the implicit solver compiles for about 10 s
def test_diffrax_stiff_kvaerno5_matches_reference(model):
    sol = jaxmbd.simulate(model, 1.0, 1e-2, solver=jaxmbd.Adaptive(diffrax.Kvaerno5(), rtol=1e-11, atol=1e-11))
    assert bool(sol.ok)
    assert angle_error(sol) <= DIFFRAX_TOL


def test_energy_conserved_without_damping(model, runs):
    e = jaxmbd.energy(model, runs["rk4"])
    assert abs(float(e["total"][0])) < 1e-12  # released from rest at the zero of potential
    assert np.max(np.abs(e["total"] - e["total"][0])) < DRIFT_TOL * E_SCALE
    assert np.max(np.abs(e["balance"])) < DRIFT_TOL * E_SCALE
    # kinetic and potential energy are exchanged at the full scale
    assert np.max(e["kinetic"]) > 0.5 * E_SCALE
    ref = reference(runs["rk4"].t)
    kinetic_ref = ref["energy"] - G * (M1 * ref["y1"] + M2 * ref["y2"])
    np.testing.assert_allclose(e["kinetic"], kinetic_ref, rtol=0, atol=DRIFT_TOL * E_SCALE)


# Energy balance of damped runs: the work is integrated with the state, error ~ RK4's.
BALANCE_TOL = 1e-8  # J, against energies of O(1..10) J


def _check_dissipative(model, sol, dissipated):
    e = jaxmbd.energy(model, sol)
    assert np.max(np.abs(e["total"] - e["total"][0] - e["work"])) < BALANCE_TOL
    assert np.all(np.diff(e["total"]) < 1e-10), "damping never adds energy"
    assert float(e["total"][0] - e["total"][-1]) > dissipated  # a noticeable loss
    return e


def test_energy_balance_spring_damper():
    model = jaxmbd.models.spring_pendulum(k=50.0, c=2.0)
    sol = jaxmbd.simulate(model, 2.0, DT, save_every=10)
    e = _check_dissipative(model, sol, 1.0)
    assert np.ptp(e["elastic"]) > 1.0  # the spring does store and return energy


def test_energy_balance_rotational_damper():
    c, k, mass, length = 0.3, 4.0, 1.0, 1.0
    model = (
        jaxmbd.ModelBuilder(gravity=(0.0, -G))
        .body("rod", mass, rod_inertia(mass, length), (0.5 * length, 0.0, 0.0))
        .revolute(("ground", "rod"), ((0.0, 0.0), (-0.5 * length, 0.0)))
        .rotational_spring_damper(("rod", "ground"), k=k, c=c, theta0=-1.0)
        .build()
    )
    sol = jaxmbd.simulate(model, 2.0, DT)
    e = _check_dissipative(model, sol, 1.0)
    # the work equals the damper's own -c int(omega^2) dt (Simpson on the 1 ms samples)
    w = np.asarray(sol.qd[:, 0, 2])
    assert float(e["work"][-1]) == pytest.approx(-c * simpson(w**2, dx=DT), abs=BALANCE_TOL)
    # and the spring's potential is 1/2 k (phi - theta0)^2
    np.testing.assert_allclose(e["elastic"], 0.5 * k * (np.asarray(sol.q[:, 0, 2]) + 1.0) ** 2, atol=1e-14)


def test_coordinate_projection():
    """Without Baumgarte and with a coarse step the constraints drift; projecting each step
    keeps them at rounding level."""
    model = jaxmbd.models.double_pendulum(alpha=0.0, beta=0.0)
    drifting = jaxmbd.simulate(model, 2.0, 1e-2)
    # the least-norm corrections move the energy too, more than the balance tolerance at this step
    with pytest.warns(jaxmbd.SimulationWarning, match="energy balance error exceeded"):
        projected = jaxmbd.simulate(model, 2.0, 1e-2, solver=jaxmbd.RK4(project=True))
    assert np.max(drifting.position_violation) > 1e-7  # the check has something to correct
    assert np.max(projected.position_violation) < 1e-12
    assert np.max(projected.velocity_violation) < 1e-12
    # projection is a small correction: same motion to the integration error
    assert np.max(np.abs(projected.q - drifting.q)) < 1e-3


def test_compound_pendulum_period():
    """Moderately large amplitude (1 rad from the downward vertical): the period from the time
    between velocity reversals equals the exact elliptic-integral period."""
    amplitude, length, mass = 1.0, 1.0, 1.0
    model = jaxmbd.models.pendulum(length=length, mass=mass, angle=-math.pi / 2 + amplitude, gravity=G)
    sol = jaxmbd.simulate(model, 2.0, DT)
    w, wdot, t = (np.asarray(a) for a in (sol.qd[:, 0, 2], sol.qdd[:, 0, 2], sol.t))
    i = np.nonzero((w[:-1] < 0) & (w[1:] >= 0))[0][0]  # the opposite extreme: half a period
    k = i if abs(w[i]) < abs(w[i + 1]) else i + 1
    t_half = t[k] - w[k] / wdot[k]  # Newton step: omega is linear to O(dt^3) at a reversal
    exact = simple_pendulum_period(0.5 * length, mass, rod_inertia(mass, length), G, amplitude)
    assert 2 * t_half == pytest.approx(exact, rel=1e-9)
    small = 2 * math.pi * math.sqrt((rod_inertia(mass, length) + mass * 0.25 * length**2) / (mass * G * 0.5 * length))
    assert exact / small - 1 > 0.05  # the amplitude matters: the linear period would fail


def test_joint_forces_newton_euler(runs):
    """Hinge forces from the multipliers equal m a - m g of each rod, with accelerations of the
    reference solution (independent of lambda), and hinge torques give J alpha."""
    sol = runs["rk4"]
    ref = reference(sol.t)
    th1, th2, w1, w2 = ref["theta1"], ref["theta2"], ref["omega1"], ref["omega2"]
    alpha = np.stack([
        np.linalg.solve(*double_pendulum_terms((a, b), (c, d), l1=L1, m1=M1, l2=L2, m2=M2, g=G))
        for a, b, c, d in zip(th1, th2, w1, w2)
    ])
    a1, a2 = alpha.T
    u = lambda th: np.stack([np.cos(th), np.sin(th)], -1)
    n = lambda th: np.stack([-np.sin(th), np.cos(th)], -1)
    acc_end1 = L1 * (a1[:, None] * n(th1) - w1[:, None] ** 2 * u(th1))  # tip of rod 1
    acc1 = 0.5 * acc_end1
    acc2 = acc_end1 + 0.5 * L2 * (a2[:, None] * n(th2) - w2[:, None] ** 2 * u(th2))
    g = np.array([0.0, -G])
    names = sol.reaction_names
    h1, h2 = names.index("hinge1"), names.index("hinge2")
    f2 = np.asarray(sol.reactions[:, h2, 1])  # on rod2, the second body of hinge2
    f2_on_1 = np.asarray(sol.reactions[:, h2, 0])
    f1 = np.asarray(sol.reactions[:, h1, 1])  # on rod1 from the ground
    np.testing.assert_allclose(f2[:, :2], M2 * acc2 - M2 * g, rtol=0, atol=FORCE_TOL)
    np.testing.assert_allclose(f2_on_1[:, :2], -f2[:, :2], rtol=0, atol=1e-12)  # action = reaction
    np.testing.assert_allclose(f1[:, :2] + f2_on_1[:, :2], M1 * acc1 - M1 * g, rtol=0, atol=FORCE_TOL)
    # torques about the centres: J2 alpha2 = (-l2/2 u2) x F2 ; J1 alpha1 = torques of both hinges
    cross = lambda r, f: r[:, 0] * f[:, 1] - r[:, 1] * f[:, 0]
    np.testing.assert_allclose(f2[:, 2], cross(-0.5 * L2 * u(th2), f2[:, :2]), atol=FORCE_TOL)
    np.testing.assert_allclose(f2[:, 2], rod_inertia(M2, L2) * a2, atol=FORCE_TOL)
    np.testing.assert_allclose(f1[:, 2] + f2_on_1[:, 2], rod_inertia(M1, L1) * a1, atol=FORCE_TOL)


def test_unconstrained_body_is_a_projectile():
    """A body with no joints at all: x = x0 + v t, y = y0 + vy t - g t^2 / 2, phi = w t."""
    b = jaxmbd.ModelBuilder()
    b.body("stone", 0.5, 1e-3, (0.1, 2.0, 0.0), qd=(1.5, 3.0, 4.0))
    sol = jaxmbd.simulate(b.build(), 0.5, 1e-2)
    t = np.asarray(sol.t)
    expected = np.stack([0.1 + 1.5 * t, 2.0 + 3.0 * t - 0.5 * 9.81 * t**2, 4.0 * t], -1)
    np.testing.assert_allclose(np.asarray(sol.q[:, 0]), expected, atol=1e-12)
    assert sol.reactions.shape[1] == 0
