"""Continuous contact: normal force laws, smooth Coulomb friction and contact force elements.

Sign conventions (SI units): the penetration depth d > 0 (m) when the bodies overlap; its rate
ddot (m/s) is > 0 while they approach (compression) and < 0 while they separate (restitution).
The normal force N >= 0 (N) pushes the bodies apart; there is never a sticking pull. Friction
opposes the slip velocity v (m/s) of the body's contact point relative to the other surface;
the bristle law's deflection z (m) has the sign of the slip that stretched it. See docs/contact.md.
"""

import functools
import operator
from collections.abc import Iterable
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from ._custom_types import Array, AugmentedBodyArray, Float, RealScalarLike
from ._forces import AbstractForce, point_load
from ._math import perp, rotate, safe_norm
from ._model import Model
from ._solution import Solution
from ._system import augment

#: A contact-law argument: a scalar or a JAX array that broadcasts with the others.
Scalars = jax.Array | float

NORMAL_LAWS = ("hertz", "hunt-crossley", "lankarani-nikravesh", "flores")
NEEDS_APPROACH = ("lankarani-nikravesh", "flores")
FRICTION_MODELS = ("tanh", "viscous", "bristle")
# Floor (m/s) on the approach velocity ddot0 that LN and Flores divide by: a contact that starts
# from rest (ddot0 -> 0) would otherwise get an unbounded damping coefficient.
MIN_APPROACH_VELOCITY = 1e-3


def _positive_power(depth, exponent):
    """d^n for d > 0, 0 for d <= 0, with a finite (zero) gradient there (double where)."""
    inside = depth > 0
    safe = jnp.where(inside, depth, 1.0)
    return jnp.where(inside, safe**exponent, 0.0)


def normal_force(
    law: str, depth: Scalars, rate: Scalars, stiffness: Scalars, exponent: Scalars, damping: Scalars,
    approach_velocity: Scalars | None = None,
) -> jax.Array:
    """Normal contact force (N), >= 0, of penetration `depth` d (m) and its `rate` ddot (m/s).

    `law` (a Python string) and its `damping` parameter:
    - "hertz": F = K d^n (`damping` unused).
    - "hunt-crossley": F = K d^n (1 + chi ddot) = K d^n + (chi K) d^n ddot, `damping` = chi (s/m).
    - "lankarani-nikravesh": F = K d^n [1 + 3 (1 - e^2)/4 ddot/ddot0], `damping` = e (-).
    - "flores": F = K d^n [1 + 8 (1 - e)/(5 e) ddot/ddot0], `damping` = e (-).
    `stiffness` K (N/m^n), `exponent` n (-), `approach_velocity` ddot0 (m/s) the penetration rate
    at impact, required for LN and Flores (floored at `MIN_APPROACH_VELOCITY`). Arguments are
    scalars or broadcastable arrays; the force is zero, with zero gradient, for d <= 0.
    """
    if law not in NORMAL_LAWS:
        raise ValueError(f"unknown normal contact law {law!r}; choose one of {NORMAL_LAWS}")
    elastic = stiffness * _positive_power(depth, exponent)
    if law == "hertz":
        return elastic
    if law == "hunt-crossley":
        factor = 1.0 + damping * rate
    else:
        if approach_velocity is None:
            raise ValueError(f"the {law!r} law needs approach_velocity (the penetration rate at impact)")
        e = damping
        c = 0.75 * (1.0 - e**2) if law == "lankarani-nikravesh" else 1.6 * (1.0 - e) / e
        factor = 1.0 + c * rate / jnp.maximum(approach_velocity, MIN_APPROACH_VELOCITY)
    elastic, factor = jnp.broadcast_arrays(elastic, factor)  # broadcastable arguments, explicitly
    force = elastic * factor
    return jnp.where(force > 0, force, 0.0)


def friction_force(slip_velocity: Scalars, normal: Scalars, mu: Scalars, smoothing: Scalars, model: str = "tanh") -> jax.Array:
    """Smooth Coulomb friction (N) opposing `slip_velocity` v (m/s), for a normal force N (N).

    - "tanh": F = -mu N tanh(v / v_s).
    - "viscous" (regularised stick): F = -mu N v / max(|v|, v_s): viscous, linear in v below
      the `smoothing` velocity v_s (m/s), exact Coulomb -mu N sign(v) above it.
    `mu` (-) the friction coefficient.
    """
    if model == "tanh":
        return -mu * normal * jnp.tanh(slip_velocity / smoothing)
    if model == "viscous":
        return -mu * normal * slip_velocity / jnp.maximum(jnp.abs(slip_velocity), smoothing)
    if model == "bristle":
        raise ValueError("the 'bristle' friction law has a deflection state: use bristle_force and bristle_step")
    raise ValueError(f"unknown friction model {model!r}; choose one of {FRICTION_MODELS}")


def max_deflection(normal: Scalars, mu: Scalars, tangential_stiffness: Scalars) -> jax.Array:
    """The bristle's sliding deflection z_max = mu N / k_t (m) for a normal force N (N), friction
    coefficient mu (-) and bristle stiffness k_t (N/m); 0 out of contact (N = 0)."""
    return jnp.asarray(mu * normal / tangential_stiffness)


def bristle_force(deflection: Scalars, normal: Scalars, mu: Scalars, tangential_stiffness: Scalars) -> jax.Array:
    """Dahl bristle friction (N): F_t = -k_t clip(z, -z_max, z_max) of the deflection z (m),
    z_max = `max_deflection(normal, mu, tangential_stiffness)`; |F_t| <= mu N."""
    z_max = max_deflection(normal, mu, tangential_stiffness)
    return -tangential_stiffness * jnp.clip(deflection, -z_max, z_max)


def bristle_step(deflection: Scalars, slip_displacement: Scalars, max_deflection: Scalars) -> jax.Array:
    """Bristle deflection (m) after the contact point slips by `slip_displacement` dx (m) at a
    constant `max_deflection` z_max (m): the exact solution of the Dahl law dz/dx = 1 - sgn(dx)
    z / z_max (dz/dt = v (1 - sgn(v) z / z_max) for any v of one sign),
    z = sgn(dx) z_max + (z0 - sgn(dx) z_max) exp(-|dx| / z_max) from z0 = clip(`deflection`,
    -z_max, z_max); 0 where z_max <= 0 (open contact). The derivative in dx at dx = 0 is the
    right one (1 - z0 / z_max). Arguments broadcast.
    """
    loaded = max_deflection > 0
    z_max = jnp.where(loaded, max_deflection, 1.0)
    z0 = jnp.clip(deflection, -z_max, z_max)
    forward = slip_displacement >= 0
    distance = jnp.where(forward, slip_displacement, -slip_displacement)  # |dx|, slope 1 at 0
    decay = jnp.exp(-distance / z_max)
    z = z0 * decay - jnp.where(forward, 1.0, -1.0) * z_max * jnp.expm1(-distance / z_max)
    return jnp.where(loaded, z, 0.0)


def bristle_history(time: jax.Array, slip_velocity: jax.Array, max_deflection: jax.Array, deflection: Scalars = 0.0) -> jax.Array:
    """Bristle deflection (n,) m along a prescribed motion sampled at `time` (n,) s, from its
    slip velocity (n,) m/s and z_max (n,) m there, starting from `deflection` m at time[0]: per
    interval `bristle_step` over the trapezoidal slip (t1 - t0) (v0 + v1) / 2 at the interval
    end's z_max, the update `simulate`'s fixed steps make at each step's end."""
    steps = 0.5 * jnp.diff(time) * (slip_velocity[1:] + slip_velocity[:-1])

    def one(z, step):
        dx, limit = step
        z = bristle_step(z, dx, limit)
        return z, z

    z0 = bristle_step(jnp.asarray(deflection, dtype=jnp.result_type(float)), 0.0, max_deflection[0])
    _, rest = jax.lax.scan(one, z0, (steps, max_deflection[1:]))
    return jnp.concatenate([z0[None], rest])


# force elements --------------------------------------------------------------------------------
class ContactKinematics(NamedTuple):
    """One contact at one instant: depth d (m), rate ddot (m/s), slip v (m/s) of the contacting
    body relative to the other surface along `tangent`, `normal` (2,) the unit direction of the
    normal force on the contacting body, `tangent` (2,) = perp(normal), `point` (2,) m global."""

    depth: jax.Array
    rate: jax.Array
    slip: jax.Array
    normal: jax.Array
    tangent: jax.Array
    point: jax.Array


def _point_velocity(q, qd, body, point):
    """Global velocity (2,) of the material point of `body` (augmented index) at global `point`."""
    return qd[body, :2] + perp(point - q[body, :2]) * qd[body, 2]


class AbstractContact(AbstractForce):
    """A compliant contact: the contacting body `body_j` against a surface on `body_i` (0 = ground).

    The normal force N = `normal_force(law, d, ddot, stiffness, exponent, damping, ddot0)` and the
    friction F_t = `friction_force(slip, N, mu, smoothing, friction)` act on body j at the contact
    point as N normal + F_t tangent, the opposite on body i. `approach_velocity` ddot0 (m/s) is
    used by LN and Flores: `simulate` replaces it by the rate at impact (its state memory); it is
    the value for a contact already closed at t0 and in direct calls (`accelerations`).
    With `friction` "bristle", F_t = `bristle_force(deflection, N, mu, tangential_stiffness)`:
    `simulate` integrates the `deflection` z (m, its state `State.deflection`); the element's
    value is the one at t0 and in direct calls. `tangential_stiffness` k_t (N/m) and
    `deflection` are used by the bristle law only, `smoothing` by the others only.
    """

    body_i: int = eqx.field(static=True)
    body_j: int = eqx.field(static=True)
    stiffness: jax.Array
    exponent: jax.Array
    damping: jax.Array
    mu: jax.Array
    smoothing: jax.Array
    approach_velocity: jax.Array
    law: str = eqx.field(static=True)
    friction: str = eqx.field(static=True)
    tangential_stiffness: jax.Array = eqx.field(default_factory=lambda: jnp.asarray(1e4), kw_only=True)
    deflection: jax.Array = eqx.field(default_factory=lambda: jnp.asarray(0.0), kw_only=True)

    @property
    def needs_memory(self) -> bool:
        return self.law in NEEDS_APPROACH

    @property
    def has_deflection(self) -> bool:
        return self.friction == "bristle"

    def kinematics(self, q: AugmentedBodyArray, qd: AugmentedBodyArray) -> ContactKinematics:
        raise NotImplementedError

    def forces(self, q: AugmentedBodyArray, qd: AugmentedBodyArray) -> tuple[ContactKinematics, Float[Array, ""], Float[Array, ""]]:
        """(ContactKinematics, N normal force N, F_t tangential force N) at augmented q, qd."""
        k, n = self.normal(q, qd)
        if self.has_deflection:
            return k, n, bristle_force(self.deflection, n, self.mu, self.tangential_stiffness)
        return k, n, friction_force(k.slip, n, self.mu, self.smoothing, self.friction)

    def normal(self, q: AugmentedBodyArray, qd: AugmentedBodyArray) -> tuple[ContactKinematics, Float[Array, ""]]:
        """(ContactKinematics, N normal force N) at augmented q, qd."""
        k = self.kinematics(q, qd)
        return k, normal_force(self.law, k.depth, k.rate, self.stiffness, self.exponent, self.damping, self.approach_velocity)

    def force_on_body(self, q: AugmentedBodyArray, qd: AugmentedBodyArray) -> tuple[Float[Array, "2"], Float[Array, "2"]]:
        """Force (2,) N on the contacting body j, global frame, and the contact point (2,) m."""
        k, n, ft = self.forces(q, qd)
        return n * k.normal + ft * k.tangent, k.point

    def generalized(self, q: AugmentedBodyArray, qd: AugmentedBodyArray, t: RealScalarLike) -> AugmentedBodyArray:
        force, point = self.force_on_body(q, qd)
        rows = q.shape[0]
        on_j = point_load(rows, self.body_j, point - q[self.body_j, :2], force)
        return on_j + point_load(rows, self.body_i, point - q[self.body_i, :2], -force)

    def potential(self, q: AugmentedBodyArray) -> Float[Array, ""]:
        d = self.kinematics(q, jnp.zeros_like(q)).depth
        return self.stiffness * _positive_power(d, self.exponent + 1.0) / (self.exponent + 1.0)

    def power_nonconservative(self, q: AugmentedBodyArray, qd: AugmentedBodyArray, t: RealScalarLike) -> Float[Array, ""]:
        # Power of the contact forces, -N ddot + F_t slip, less the elastic part -K d^n ddot.
        k, n, ft = self.forces(q, qd)
        return (self.stiffness * _positive_power(k.depth, self.exponent) - n) * k.rate + ft * k.slip


class GroundContact(AbstractContact):
    """A circle of `radius` r (m) centred at body-fixed `point` (2,) m on body j against the ground
    line through (0, `ground_height` m) at `ground_angle` (rad, counter-clockwise from +x); the
    ground is the half-plane below the line. body_i = 0. The contact point is the projection of
    the circle's centre on the line; the tangent is the line's direction (+x for angle 0)."""

    point: jax.Array
    radius: jax.Array
    ground_height: jax.Array
    ground_angle: jax.Array

    def kinematics(self, q: AugmentedBodyArray, qd: AugmentedBodyArray) -> ContactKinematics:
        j = self.body_j
        centre = q[j, :2] + rotate(q[j, 2], self.point)
        tangent = jnp.stack([jnp.cos(self.ground_angle), jnp.sin(self.ground_angle)])
        normal = perp(tangent)
        height = jnp.dot(normal, centre - jnp.stack([jnp.zeros(()), self.ground_height]))
        point = centre - height * normal
        v = _point_velocity(q, qd, j, point)
        return ContactKinematics(self.radius - height, -jnp.dot(normal, v), jnp.dot(tangent, v), normal, tangent, point)


class CircleContact(AbstractContact):
    """Circle `radius_i` (m) at body-fixed `point_i` (2,) m of body i against circle `radius_j` at
    `point_j` of body j, both convex (outside each other), e.g. a femoral condyle on a tibial
    plateau. The normal points from centre i to centre j; the contact point lies midway through
    the overlap on the line of centres; the tangent is perp(normal)."""

    point_i: jax.Array
    point_j: jax.Array
    radius_i: jax.Array
    radius_j: jax.Array

    def kinematics(self, q: AugmentedBodyArray, qd: AugmentedBodyArray) -> ContactKinematics:
        ci = q[self.body_i, :2] + rotate(q[self.body_i, 2], self.point_i)
        cj = q[self.body_j, :2] + rotate(q[self.body_j, 2], self.point_j)
        distance = safe_norm(cj - ci)
        normal = (cj - ci) / jnp.where(distance > 0, distance, 1.0)
        tangent = perp(normal)
        depth = self.radius_i + self.radius_j - distance
        point = ci + (self.radius_i - 0.5 * depth) * normal
        v = _point_velocity(q, qd, self.body_j, point) - _point_velocity(q, qd, self.body_i, point)
        return ContactKinematics(depth, -jnp.dot(normal, v), jnp.dot(tangent, v), normal, tangent, point)


# approach-velocity memory (state of the integrator, see docs/contact.md) -----------------------
def _contact_indices(model, has_state) -> tuple[int, ...]:
    """Indices in `model.forces` of the contacts for which `has_state(contact)` (static)."""
    return tuple(i for i, f in enumerate(model.forces) if isinstance(f, AbstractContact) and has_state(f))


def _with_contact_field(model, indices, field, values):
    """The model with the `field` of each contact `model.forces[i]`, i in `indices`, set from
    `values` (len(indices),) in that order."""
    if not indices:
        return model
    return eqx.tree_at(lambda m: [getattr(m.forces[i], field) for i in indices], model, [values[k] for k in range(len(indices))])


def memory_indices(model) -> tuple[int, ...]:
    """Indices in `model.forces` of the contacts whose law needs the approach velocity (static)."""
    return _contact_indices(model, lambda f: f.needs_memory)


def with_memory(model, memory):
    """The model with each memory contact's `approach_velocity` set from `memory` (ncontact,) m/s."""
    return _with_contact_field(model, memory_indices(model), "approach_velocity", memory)


def _depths_rates(model, q, qd):
    """Depths (m) and rates (m/s) of the memory contacts, (ncontact,) each, for q, qd (nbody, 3)."""
    qa, qda = augment(q), augment(qd)
    ks = [model.forces[i].kinematics(qa, qda) for i in memory_indices(model)]
    return jnp.stack([k.depth for k in ks]), jnp.stack([k.rate for k in ks])


def initial_memory(model, q, qd):
    """Memory at t0 (ncontact,) m/s: the current rate for an open contact, the element's
    `approach_velocity` for one already closed."""
    depth, rate = _depths_rates(model, q, qd)
    stored = jnp.stack([model.forces[i].approach_velocity for i in memory_indices(model)])
    return jnp.where(depth > 0, stored, rate)


def _hermite_crossing(d0, s0, d1, s1, iterations=4):
    """Root theta in [0, 1] of the cubic Hermite interpolant with values d0 <= 0 < d1 and slopes
    s0, s1 (per unit theta), by Newton from the linear guess; returns the slope there."""
    basis = lambda t: (2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2)
    slope = lambda t: (6 * t**2 - 6 * t, 3 * t**2 - 4 * t + 1, -6 * t**2 + 6 * t, 3 * t**2 - 2 * t)
    combine = lambda w: w[0] * d0 + w[1] * s0 + w[2] * d1 + w[3] * s1
    gap = d1 - d0
    theta = jnp.clip(-d0 / jnp.where(gap > 0, gap, 1.0), 0.0, 1.0)
    for _ in range(iterations):
        ds = combine(slope(theta))
        theta = jnp.clip(theta - combine(basis(theta)) / jnp.where(jnp.abs(ds) > 0, ds, 1.0), 0.0, 1.0)
    return combine(slope(theta))


def step_memory(model, q0, qd0, q1, qd1, memory, h):
    """Memory (ncontact,) m/s after a fixed step of `h` s from (q0, qd0) to (q1, qd1) (nbody, 3):
    the current rate if the contact is open at the step's end; if it closed during the step, the
    rate at the impact instant located on the cubic Hermite interpolant of d(t) over the step (so
    that its sensitivity to the impact time is right); else the `memory` held from the step's start."""
    d0, r0 = _depths_rates(model, q0, qd0)
    d1, r1 = _depths_rates(model, q1, qd1)
    began = (d0 <= 0) & (d1 > 0)
    slope = _hermite_crossing(jnp.where(began, d0, -1.0), h * r0, jnp.where(began, d1, 1.0), h * r1)
    return jnp.where(d1 <= 0, r1, jnp.where(began, slope / h, memory))


def memory_rate(model, q, qd, qdd, memory, relaxation, ramp):
    """d memory / dt (ncontact,) m/s^2 = (1 - s(d)) [d(ddot)/dt + (ddot - memory) / relaxation].

    Open (d <= 0): the exact time derivative of the penetration rate ddot keeps the memory on it,
    and the relaxation term (`relaxation` s) brings it back there after a separation (re-arming).
    Closed: s(d) = min(d / ramp, 1) rises over the first `ramp` m of penetration and the memory is
    held. The ramp keeps the right-hand side continuous at impact, so that sensitivities (autodiff
    and finite differences alike) of the approach velocity to the impact time are right; a hard
    switch would drop that term (no saltation correction), see docs/contact.md.
    """
    (depth, rate), (_, rate_dot) = jax.jvp(lambda a, b: _depths_rates(model, a, b), (q, qd), (qd, qdd))
    closed = jnp.clip(depth / ramp, 0.0, 1.0)
    return (1.0 - closed) * (rate_dot + (rate - memory) / relaxation)


# bristle deflection (state of the integrator, see docs/contact.md) -----------------------------
def deflection_indices(model) -> tuple[int, ...]:
    """Indices in `model.forces` of the bristle-friction contacts (static)."""
    return _contact_indices(model, lambda f: f.has_deflection)


def with_deflection(model, deflection):
    """The model with each bristle contact's `deflection` set from `deflection` (ndeflection,) m."""
    return _with_contact_field(model, deflection_indices(model), "deflection", deflection)


def with_contact_state(model, memory=None, deflection=None):
    """The model with its memory contacts' approach velocities from `memory` (nmemory,) m/s and
    its bristle contacts' deflections from `deflection` (ndeflection,) m; None leaves them."""
    model = model if memory is None else with_memory(model, memory)
    return model if deflection is None else with_deflection(model, deflection)


def _slips_limits(model, q, qd):
    """Slip velocities (m/s) and z_max (m) of the bristle contacts, (ndeflection,) each, for q, qd
    (nbody, 3) (the model's approach velocities set)."""
    qa, qda = augment(q), augment(qd)
    out = [model.forces[i].normal(qa, qda) for i in deflection_indices(model)]
    limits = [max_deflection(n, model.forces[i].mu, model.forces[i].tangential_stiffness) for i, (_, n) in zip(deflection_indices(model), out)]
    return jnp.stack([k.slip for k, _ in out]), jnp.stack(limits)


def initial_deflection(model):
    """Deflection at t0 (ndeflection,) m: each bristle contact's `deflection`."""
    return jnp.stack([model.forces[i].deflection for i in deflection_indices(model)])


def stage_deflection(model, q, qd, deflection, elapsed):
    """Deflection (ndeflection,) m at a stage of a fixed step, `elapsed` s after the step's start
    where it was `deflection`: `bristle_step` over the slip `elapsed` v at the stage's v and z_max."""
    slip, limit = _slips_limits(model, q, qd)
    return bristle_step(deflection, elapsed * slip, limit)


def step_deflection(model, q0, qd0, q1, qd1, deflection, h):
    """Deflection (ndeflection,) m after a fixed step of `h` s from (q0, qd0) to (q1, qd1):
    `bristle_step` over the trapezoidal slip h (v0 + v1) / 2 at the step end's z_max (as
    `bristle_history`)."""
    v0, _ = _slips_limits(model, q0, qd0)
    v1, limit = _slips_limits(model, q1, qd1)
    return bristle_step(deflection, 0.5 * h * (v0 + v1), limit)


def deflection_rate(model, q, qd, deflection, relaxation):
    """d deflection / dt (ndeflection,) m/s: the Dahl law v (1 - sgn(v) z / z_max) = v - |v| z / z_max
    while closed; -z / `relaxation` (s) while open (z_max = 0), so that a contact closes from z = 0."""
    slip, limit = _slips_limits(model, q, qd)
    loaded = limit > 0
    closed = slip - jnp.abs(slip) * deflection / jnp.where(loaded, limit, 1.0)
    return jnp.where(loaded, closed, -deflection / relaxation)


# post-processing -------------------------------------------------------------------------------
def _contacts(model):
    return [f for f in model.forces if isinstance(f, AbstractContact)]


def contact_forces(model: Model, solution: Solution) -> dict[str, tuple[jax.Array, jax.Array]]:
    """Per contact name: (force (ns, 2) N on the contacting body, contact point (ns, 2) m), both
    in the global frame, at the saved times of an (unbatched) `Solution` from `simulate`."""
    memory, deflection = solution.contact_memory, solution.contact_deflection
    if memory_indices(model) and memory is None:
        raise ValueError("this model has LN/Flores contacts: pass the Solution that simulate returned")
    if deflection_indices(model) and deflection is None:
        raise ValueError("this model has bristle-friction contacts: pass the Solution that simulate returned")

    def at(q, qd, m, z):
        mod = with_contact_state(model, m, z)
        qa, qda = augment(q), augment(qd)
        return [f.force_on_body(qa, qda) for f in _contacts(mod)]

    out = jax.vmap(at)(solution.q, solution.qd, memory, deflection)
    return {f.name: pair for f, pair in zip(_contacts(model), out)}


def ground_reaction(model: Model, solution: Solution, bodies: Iterable[str] | None = None) -> tuple[jax.Array, jax.Array]:
    """Total ground reaction on the model: force (ns, 2) N on the bodies and the centre of
    pressure cop_x (ns,) m, the vertical-force-weighted x of the ground contact points (nan where
    the vertical force is zero). `bodies`: names of the bodies to include (default all)."""
    forces = contact_forces(model, solution)
    keep = None if bodies is None else {model.body_index(b) for b in bodies}
    chosen = [
        forces[f.name] for f in _contacts(model)
        if isinstance(f, GroundContact) and (keep is None or f.body_j in keep)
    ]
    if not chosen:
        raise ValueError("no ground contacts on the chosen bodies")
    total = functools.reduce(operator.add, [f for f, _ in chosen])
    moment = functools.reduce(operator.add, [f[:, 1] * p[:, 0] for f, p in chosen])
    loaded = total[:, 1] > 0
    return total, jnp.where(loaded, moment / jnp.where(loaded, total[:, 1], 1.0), jnp.nan)
