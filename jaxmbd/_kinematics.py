"""Kinematic analysis: Newton-Raphson position solve with implicit gradients, velocity and
acceleration solves, assembly of consistent initial conditions."""

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._compile import jit
from ._custom_types import ArrayLike, BodyArray, BoolScalar, Float, RealScalarLike
from ._checks import check_constraint_rank, check_fully_driven, check_history_size, check_model_values, check_positive, check_time_grid
from ._linalg import min_norm_correction
from ._model import Model
from ._reactions import instant_outputs, make_solution
from ._solution import RESULTS, Solution, finish, first_failure
from ._square import inverse, singular_start, smallest_singular_estimate, solve_square, solve_with_inverse
from ._system import constraint_system, generalized_forces, gravity_forces

# Relative reciprocal condition number below which a square Jacobian counts as singular.
SINGULAR_RCOND = 1e-12
# Inverse-iteration steps per instant for that estimate, each from the previous instant's vector.
SINGULAR_ITERATIONS = 3
# ... and at the first instant, from a fixed vector.
SINGULAR_START_ITERATIONS = 30
# Position solves start with chord steps (the previous instant's Phi_q^-1, no new elimination)
# while each cuts max|Phi| by this factor, at most CHORD_STEPS of them; Newton finishes.
CHORD_CONTRACTION = 0.25
CHORD_STEPS = 12


def _newton(residual_and_jac, q0, tol, max_iter, least_norm):
    """Newton iterations q <- q - J^+ Phi until max|Phi| < tol; returns (q, converged)."""

    def cond(state):
        _, it, err = state
        return (err >= tol) & (it < max_iter) & jnp.isfinite(err)

    def body(state):
        q, it, _ = state
        phi, jac = residual_and_jac(q)
        dq = min_norm_correction(jac, phi)[0] if least_norm else solve_square(jac, phi)
        q = q - dq.reshape(q.shape)
        return q, it + 1, jnp.max(jnp.abs(residual_and_jac(q)[0]), initial=0.0)

    err0 = jnp.max(jnp.abs(residual_and_jac(q0)[0]), initial=0.0)
    q, _, err = jax.lax.while_loop(cond, body, (q0, 0, err0))
    return q, err < tol


def solve_position(
    model: Model, t: RealScalarLike, q_guess: Float[ArrayLike, "nbody 3"], *, tol: float = 1e-12, max_iter: int = 50
) -> tuple[BodyArray, BoolScalar]:
    """Solve Phi(q, t) = 0 for a zero-dof model from q_guess (nbody, 3); returns (q, converged).

    Gradients with respect to model parameters and t follow the implicit function theorem
    dq = -Phi_q^-1 dPhi, applied through one differentiable Newton correction at the converged
    point; the iterations themselves are not differentiated.
    """
    q_guess = jax.lax.stop_gradient(jnp.asarray(q_guess, dtype=float))
    static_model = jax.lax.stop_gradient(model)
    t_static = jax.lax.stop_gradient(t)

    def residual_and_jac(q):
        sys = constraint_system(static_model, q, jnp.zeros_like(q), t_static)
        return sys.phi, sys.jac

    q_star, converged = _newton(residual_and_jac, q_guess, tol, max_iter, least_norm=False)
    q_star = jax.lax.stop_gradient(q_star)
    jac = jax.lax.stop_gradient(residual_and_jac(q_star)[1])
    phi = constraint_system(model, q_star, jnp.zeros_like(q_star), t).phi
    return q_star - solve_square(jac, phi).reshape(q_star.shape), converged


def solve_velocity(model: Model, q: BodyArray, t: RealScalarLike) -> BodyArray:
    """qd (nbody, 3) from Phi_q qd = -Phi_t (zero-dof model)."""
    sys = constraint_system(model, q, jnp.zeros_like(q), t)
    return solve_square(sys.jac, -sys.phi_t).reshape(q.shape)


def solve_acceleration(model: Model, q: BodyArray, qd: BodyArray, t: RealScalarLike) -> BodyArray:
    """qdd (nbody, 3) from Phi_q qdd = gamma (zero-dof model)."""
    sys = constraint_system(model, q, qd, t)
    return solve_square(sys.jac, sys.gamma).reshape(q.shape)


def assemble(
    model: Model,
    t: RealScalarLike = 0.0,
    *,
    q: Float[ArrayLike, "nbody 3"] | None = None,
    qd: Float[ArrayLike, "nbody 3"] | None = None,
    tol: float = 1e-12,
    max_iter: int = 50,
) -> tuple[BodyArray, BodyArray, BoolScalar]:
    """Consistent initial conditions near a rough guess, for any number of degrees of freedom.

    Least-norm Gauss-Newton corrections bring q (default `model.q0`) onto Phi(q, t) = 0, then qd
    (default `model.qd0`) is projected onto Phi_q qd + Phi_t = 0 with the least change.
    Returns (q, qd, converged); use `model.replace(q0=q, qd0=qd)` to keep them.
    """
    return _assemble(model, t, q, qd, tol=tol, max_iter=max_iter)


@functools.partial(jit, static_argnames=("tol", "max_iter"))
def _assemble(model, t, q, qd, *, tol, max_iter):
    model = model.prepared()
    q = model.q0 if q is None else jnp.asarray(q, dtype=float)
    qd = model.qd0 if qd is None else jnp.asarray(qd, dtype=float)
    if model.nconstraints == 0:
        return q, qd, jnp.asarray(True)

    def residual_and_jac(x):
        sys = constraint_system(model, x, jnp.zeros_like(x), t)
        return sys.phi, sys.jac

    q, converged = _newton(residual_and_jac, q, tol, max_iter, least_norm=True)
    sys = constraint_system(model, q, qd, t)
    dqd, _ = min_norm_correction(sys.jac, sys.jac @ qd.reshape(-1) + sys.phi_t)
    return q, qd - dqd.reshape(q.shape), converged


def kinematics(
    model: Model,
    t1: float,
    dt: float,
    *,
    t0: float = 0.0,
    q_guess: Float[ArrayLike, "nbody 3"] | None = None,
    tol: float = 1e-12,
    max_iter: int = 50,
    throw: bool = True,
) -> Solution:
    """Kinematic analysis of a zero-dof (fully driven) model on t0, t0 + dt, ..., t1.

    Position from the prediction q + dt qd + dt^2/2 qdd of the previous time's solution (the
    first from `q_guess`, default `model.q0`): chord steps with the previous time's Phi_q^-1
    while they converge fast, then Newton-Raphson to `tol`. Then velocity and acceleration, then
    inverse dynamics: multipliers, joint reactions and driver forces (`Solution.driver_reactions`),
    all from one elimination of Phi_q per time, and an estimate of its smallest singular value
    (`Solution.jacobian_sigma_min`).

    **Raises:** before tracing, `ValueError` for a bad time grid or option and `ModelError` if
    the model does not have zero degrees of freedom or holds non-finite or non-physical values;
    with `throw`, `SimulationError` naming the time where Newton failed, Phi_q became singular
    or a result became non-finite (later samples then hold the last good one).
    """
    check_fully_driven(model, "kinematics")
    t0, t1, dt = float(t0), float(t1), float(dt)
    nsteps = check_time_grid(t0, t1, dt, "kinematics", allow_empty=True)
    check_positive("kinematics", tol=tol, max_iter=max_iter)
    check_history_size(model, nsteps + 1, "kinematics")
    check_model_values(model, "kinematics")
    q_guess = model.q0 if q_guess is None else jnp.asarray(q_guess, dtype=float)
    check_constraint_rank(model, q_guess, t0, "kinematics")
    sol = _kinematics(model, q_guess, t0=t0, dt=dt, nsteps=nsteps, tol=float(tol), max_iter=int(max_iter))
    return finish(sol, throw)


@functools.partial(jit, static_argnames=("t0", "dt", "nsteps", "tol", "max_iter"))
def _kinematics(model, q_guess, *, t0, dt, nsteps, tol, max_iter):
    ts = t0 + dt * jnp.arange(nsteps + 1)
    model = model.prepared()
    static = jax.lax.stop_gradient(model)
    weight = gravity_forces(model)
    q_guess = jax.lax.stop_gradient(q_guess)

    def at(carry, x):
        t, first = x
        held, jac_inv, u, status, t_fail, row = carry
        active = status == RESULTS.successful
        q_star, phi, jac, converged = _position(static, t, _predict(held, dt), jac_inv, active, tol, max_iter)
        jac_inv = inverse(jac, floored=True)
        iterations = jnp.where(first, SINGULAR_START_ITERATIONS, SINGULAR_ITERATIONS)
        smin, u = smallest_singular_estimate(jac_inv, u, iterations)
        rcond = smin / jnp.maximum(jnp.linalg.norm(jac), 1e-300)
        status, t_fail, row = first_failure(
            status, t_fail, row, RESULTS.singular_jacobian, rcond < SINGULAR_RCOND, t, jnp.argmax(jnp.abs(u))
        )
        status, t_fail, row = first_failure(status, t_fail, row, RESULTS.newton_failed, ~converged, t, jnp.argmax(jnp.abs(phi)))
        new = _derived(model, t, q_star, jac, jac_inv, weight)
        held = jax.tree.map(lambda a, b: jnp.where(status == RESULTS.successful, a, b), new, held)
        return (held, jac_inv, u, status, t_fail, row), (held, smin)

    def derived_shape(q):
        eye = jnp.eye(q.size, dtype=q.dtype)
        return _derived(model, t0, q, eye, eye, weight)

    shapes = jax.eval_shape(derived_shape, q_guess)
    held0 = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)._replace(q=q_guess)
    jac_inv0 = inverse(constraint_system(static, q_guess, jnp.zeros_like(q_guess), t0).jac, floored=True)
    u0 = singular_start(model.nconstraints, q_guess.dtype)
    carry0 = (held0, jac_inv0, u0, jnp.asarray(RESULTS.successful), jnp.asarray(jnp.nan), jnp.asarray(-1))
    (_, _, _, status, t_fail, row), (out, smin) = jax.lax.scan(at, carry0, (ts, jnp.arange(nsteps + 1) == 0))
    sol = make_solution(model, ts, out.q, out.qd, out.qdd, out.lam, out.outputs, jnp.zeros_like(ts), status, t_fail, row)
    return dataclasses.replace(sol, jacobian_sigma_min=smin)


class _Instant(NamedTuple):
    """What the kinematic analysis keeps of one instant."""

    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    lam: jax.Array
    outputs: tuple


def _predict(held: _Instant, dt):
    """Start of the next position solve: q + dt qd + dt^2/2 qdd from the last solved instant."""
    return jax.lax.stop_gradient(held.q + dt * held.qd + 0.5 * dt * dt * held.qdd)


def _position(static, t, q, jac_inv, active, tol, max_iter):
    """Phi(q, t) = 0 from q (nbody, 3), for `active` runs only: chord steps q <- q - J0^-1 Phi
    with the inverse jac_inv (n, n) of a nearby Phi_q (the previous instant's) while each cuts
    max|Phi| at least by CHORD_CONTRACTION (at most CHORD_STEPS), then Newton-Raphson steps
    with a fresh Phi_q while max|Phi| >= tol (at most `max_iter`). Returns (q, Phi, Phi_q at q,
    converged); no derivatives."""

    def residual(q):
        return constraint_system(static, q, jnp.zeros_like(q), t).phi

    def residual_and_jac(q):
        sys = constraint_system(static, q, jnp.zeros_like(q), t)
        return sys.phi, sys.jac

    def error(phi):
        return jnp.max(jnp.abs(phi), initial=0.0)

    def contracting(state):
        _, phi, it, going = state
        return going & (error(phi) >= tol) & (it < CHORD_STEPS)

    def chord(state):
        q, phi, it, _ = state
        trial = q - (jac_inv @ phi).reshape(q.shape)
        phi_trial = residual(trial)
        better = error(phi_trial) < CHORD_CONTRACTION * error(phi)  # False for nan
        return jnp.where(better, trial, q), jnp.where(better, phi_trial, phi), it + 1, better

    q, _, _, _ = jax.lax.while_loop(contracting, chord, (q, residual(q), 0, active))

    def unconverged(state):
        _, phi, _, it = state
        err = error(phi)
        return active & (err >= tol) & (it < max_iter) & jnp.isfinite(err)

    def newton(state):
        q, phi, jac, it = state
        q = q - solve_square(jac, phi).reshape(q.shape)
        return (q, *residual_and_jac(q), it + 1)

    q, phi, jac, _ = jax.lax.while_loop(unconverged, newton, (q, *residual_and_jac(q), 0))
    return q, phi, jac, error(phi) < tol


def _derived(model, t, q_star, jac, jac_inv, weight) -> _Instant:
    """Velocity, acceleration, multipliers and reactions at the solved posture q_star, all from
    the one inverse jac_inv of Phi_q = `jac` there. One more Newton correction with it, through
    which derivatives with respect to the model and t follow the implicit function theorem
    (dq = -Phi_q^-1 dPhi; the iterations themselves are not differentiated); the solves carry
    their own derivatives (`solve_with_inverse`)."""
    phi = constraint_system(model, q_star, jnp.zeros_like(q_star), t).phi
    q = q_star - solve_with_inverse(jax.lax.stop_gradient(jac), jac_inv, phi).reshape(q_star.shape)
    sys = constraint_system(model, q, jnp.zeros_like(q), t)
    qd = solve_with_inverse(sys.jac, jac_inv, -sys.phi_t).reshape(q.shape)
    sys = constraint_system(model, q, qd, t)
    qdd = solve_with_inverse(sys.jac, jac_inv, sys.gamma).reshape(q.shape)
    rhs = generalized_forces(model, q, qd, t, weight).reshape(-1) - model.mass_diagonal() * qdd.reshape(-1)
    lam = solve_with_inverse(sys.jac, jac_inv, rhs, True)
    return _Instant(q, qd, qdd, lam, instant_outputs(model, sys, q, qd, t, lam))
