"""Kinematic analysis against closed forms: slider-crank (offset) and four-bar (Freudenstein);
Newton convergence, implicit-function gradients, assembly and the zero-dof check."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

import jaxmbd
from helpers import central_difference, wrap

# Newton is run to |Phi| < 1e-12; positions of O(0.1 m) and their derivatives agree to this.
KIN_TOL = 1e-10
# Derivatives of a position solved to 1e-12: IFT gradient vs the closed form.
GRAD_TOL = 1e-10
# Central differences of repeated solves, step 1e-6 relative: truncation ~1e-12, rounding ~1e-10.
FD_RTOL = 1e-7

R, L, E = 0.1, 0.3, 0.05  # slider-crank: crank, rod, offset (m)
TH0, OMEGA = 0.3, 2 * math.pi  # crank angle theta0 + omega t (rad, rad/s)
T_REV = 2 * math.pi / OMEGA  # one crank revolution (s)
DT = T_REV / 100


def slider_closed_form(th, r=R, l=L, e=E):
    """x, dx/dth, d2x/dth2 of the slider for x = r cos th + sqrt(l^2 - (r sin th - e)^2)."""
    s, s1, s2 = r * np.sin(th) - e, r * np.cos(th), -r * np.sin(th)
    w = np.sqrt(l**2 - s**2)
    w1 = -s * s1 / w
    w2 = -(s1**2 + s * s2) / w - s**2 * s1**2 / w**3
    return r * np.cos(th) + w, -r * np.sin(th) + w1, -r * np.cos(th) + w2


@pytest.fixture(scope="module")
def slider_crank():
    return jaxmbd.models.slider_crank(crank=R, rod=L, offset=E, omega=OMEGA, theta0=TH0)


@pytest.fixture(scope="module")
def slider_solution(slider_crank):
    return jaxmbd.kinematics(slider_crank, T_REV, DT)


def test_slider_crank_full_revolution(slider_solution):
    sol = slider_solution
    th = TH0 + OMEGA * np.asarray(sol.t)
    x, x1, x2 = slider_closed_form(th)
    slider = 2  # bodies: crank, rod, slider
    np.testing.assert_allclose(sol.q[:, slider, 0], x, rtol=0, atol=KIN_TOL)
    np.testing.assert_allclose(sol.qd[:, slider, 0], x1 * OMEGA, rtol=0, atol=KIN_TOL)
    np.testing.assert_allclose(sol.qdd[:, slider, 0], x2 * OMEGA**2, rtol=0, atol=KIN_TOL * OMEGA**2)
    # the slider stays on its line and does not turn; the crank follows its driver
    np.testing.assert_allclose(sol.q[:, slider, 1:], np.broadcast_to([E, 0.0], (len(th), 2)), atol=KIN_TOL)
    np.testing.assert_allclose(sol.q[:, 0, 2], th, atol=KIN_TOL)
    # rod angle: sin(beta) = (e - r sin th) / l, the rod pointing towards +x
    np.testing.assert_allclose(np.sin(sol.q[:, 1, 2]), (E - R * np.sin(th)) / L, atol=KIN_TOL)
    assert np.all(np.cos(sol.q[:, 1, 2]) > 0)
    assert np.max(sol.position_violation) < 1e-12
    assert np.max(sol.velocity_violation) < 1e-12


A4, B4, C4, D4 = 0.1, 0.35, 0.3, 0.4  # four-bar: crank, coupler, rocker, ground (m)


def freudenstein_rocker(th2, branch):
    """Rocker angle th4 from K1 cos th4 + K2 sin th4 = K3 by the tangent half-angle substitution
    t = tan(th4 / 2): (K3 + K1) t^2 - 2 K2 t + (K3 - K1) = 0, written with atan2 so that
    th4 = pi is not special. `branch` is +1 or -1 (the sign of the square root)."""
    px, py = D4 - A4 * np.cos(th2), -A4 * np.sin(th2)  # O4 - A
    k1, k2 = 2 * C4 * px, 2 * C4 * py
    k3 = B4**2 - C4**2 - px**2 - py**2
    disc = k1**2 + k2**2 - k3**2
    assert np.all(disc > 0), "Grashof crank-rocker: no dead point"
    return 2 * np.arctan2(k2 + branch * np.sqrt(disc), k3 + k1)


@pytest.fixture(scope="module")
def four_bar():
    return jaxmbd.models.four_bar(ground=D4, crank=A4, coupler=B4, rocker=C4, omega=OMEGA, theta0=TH0)


def test_four_bar_rocker_against_freudenstein(four_bar):
    # the zoo assembles the elbow-up branch: rocker tip above the ground line at t = 0
    branch = next(s for s in (1, -1) if np.sin(freudenstein_rocker(TH0, s)) > 0)
    sol = jaxmbd.kinematics(four_bar, T_REV, DT)
    th2 = TH0 + OMEGA * np.asarray(sol.t)
    th4 = freudenstein_rocker(th2, branch)
    np.testing.assert_allclose(wrap(sol.q[:, 2, 2] - th4), 0.0, atol=KIN_TOL)
    # and the rocker's angular velocity: d th4/dt by central differences of the closed form
    h = 1e-5
    w4 = wrap(freudenstein_rocker(th2 + h, branch) - freudenstein_rocker(th2 - h, branch)) / (2 * h) * OMEGA
    np.testing.assert_allclose(sol.qd[:, 2, 2], w4, rtol=0, atol=1e-8)  # O(h^2) differences
    # the rocker really rocks (sanity: the check is not trivial), the crank turns fully
    assert np.ptp(th4) > 0.5 and np.ptp(th2) == pytest.approx(2 * math.pi)


def _with_rod_half(model, half):
    """Slider-crank with the wrist pin at `half` m from the rod's centre (rod length L/2 + half)."""
    revolute = model.joints[0]
    assert revolute.names[2] == "wrist-pin"
    return eqx.tree_at(lambda m: m.joints[0].points_i, model, revolute.points_i.at[2, 0].set(half))


T_SOLVE = 0.37
# one compiled solve shared by the tests below (the model is a traced argument)
solve = jax.jit(jaxmbd.solve_position, static_argnames=("tol", "max_iter"))


def _exact_q(model, t):
    """Positions from the converged kinematic solution (used as a guess of known quality)."""
    return solve(model, t, model.q0)[0]


def test_newton_converges_from_perturbed_guess(slider_crank):
    q_true = _exact_q(slider_crank, T_SOLVE)
    rng = np.random.default_rng(0)
    guess = q_true + jnp.asarray(rng.normal(scale=0.02, size=q_true.shape))
    q, converged = solve(slider_crank, T_SOLVE, guess)
    assert bool(converged)
    x, _, _ = slider_closed_form(TH0 + OMEGA * T_SOLVE)
    assert abs(float(q[2, 0]) - x) < 1e-12
    np.testing.assert_allclose(q, q_true, atol=1e-12)


def test_position_gradient_wrt_length(slider_crank):
    """d x_slider / d (rod length) through solve_position: closed form, finite differences, and
    independence of the number of Newton iterations (implicit function theorem, no unrolling)."""
    half0 = 0.5 * L
    guess_exact = _exact_q(slider_crank, T_SOLVE)
    guess_far = slider_crank.q0  # crank at theta0, many iterations away from t = T_SOLVE

    def slider_x(half, guess, max_iter=50):
        q, _ = jaxmbd.solve_position(_with_rod_half(slider_crank, half), T_SOLVE, guess, max_iter=max_iter)
        return q[2, 0]

    # one compiled program for every case: the iteration limit is a traced argument, and the
    # finite differences below evaluate its value
    value_and_grad = jax.jit(jax.value_and_grad(slider_x))
    grad = lambda half, guess, max_iter: value_and_grad(half, guess, max_iter)[1]
    g_far = grad(half0, guess_far, 50)
    g_far_many = grad(half0, guess_far, 500)
    g_exact = grad(half0, guess_exact, 50)  # zero Newton iterations needed
    s = R * math.sin(TH0 + OMEGA * T_SOLVE) - E
    analytic = L / math.sqrt(L**2 - s**2)  # d/dl of sqrt(l^2 - s^2)
    for g in (g_far, g_far_many, g_exact):
        assert abs(float(g) - analytic) < GRAD_TOL
    fd = central_difference(lambda p: value_and_grad(float(p[0]), guess_exact, 50)[0], [half0])[0]
    assert float(g_far) == pytest.approx(fd, rel=FD_RTOL)


def test_position_derivative_wrt_time_is_velocity(slider_crank):
    """dq/dt of the solved position (forward mode through the IFT) is the velocity solve."""
    guess = _exact_q(slider_crank, T_SOLVE)
    dqdt = jax.jit(jax.jacfwd(lambda t: jaxmbd.solve_position(slider_crank, t, guess)[0]))(jnp.asarray(T_SOLVE))
    _, x1, _ = slider_closed_form(TH0 + OMEGA * T_SOLVE)
    assert abs(float(dqdt[2, 0]) - x1 * OMEGA) < GRAD_TOL
    np.testing.assert_allclose(dqdt, jaxmbd.solve_velocity(slider_crank, guess, T_SOLVE), atol=GRAD_TOL)


def test_assemble_fixes_rough_guess():
    model = jaxmbd.models.double_pendulum(theta1=-0.4, theta2=0.3)
    assert model.ndof == 2
    rng = np.random.default_rng(1)
    q_rough = model.q0 + jnp.asarray(rng.normal(scale=0.05, size=(2, 3)))
    qd_rough = jnp.asarray(rng.normal(size=(2, 3)))
    q, qd, converged = jaxmbd.assemble(model, q=q_rough, qd=qd_rough)
    assert bool(converged)
    sys = jaxmbd.constraint_system(model, q, qd, 0.0)
    assert np.max(np.abs(sys.phi)) < 1e-12
    assert np.max(np.abs(sys.jac @ qd.reshape(-1) + sys.phi_t)) < 1e-12
    # the rods keep (nearly) the rough guess's angles: assembly moved them by O(noise)
    assert np.max(np.abs(np.asarray(q - q_rough))) < 0.2
    # the velocity correction is the least-norm one: orthogonal to every admissible velocity
    null = scipy.linalg.null_space(np.asarray(sys.jac))
    assert null.shape[1] == 2
    np.testing.assert_allclose(null.T @ np.asarray(qd - qd_rough).reshape(-1), 0.0, atol=1e-12)


def test_kinematics_requires_zero_dof():
    with pytest.raises(jaxmbd.ModelError, match=r"\b2 degrees of freedom"):
        jaxmbd.kinematics(jaxmbd.models.double_pendulum(), 0.1, 0.01)
    over = (
        jaxmbd.ModelBuilder()
        .body("rod", 1.0, 0.1, (0.5, 0.0, 0.0))
        .revolute(("ground", "rod"), ((0.0, 0.0), (-0.5, 0.0)))
        .angle_driver("rod", jaxmbd.Linear(0.0, 1.0))
        .relative_angle_driver(("rod", "ground"), jaxmbd.Linear(0.0, 1.0))
        .build()
    )
    assert over.ndof == -1
    with pytest.raises(jaxmbd.ModelError, match=r"-1 degrees of freedom"):
        jaxmbd.kinematics(over, 0.1, 0.01)
