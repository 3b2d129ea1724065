"""Driver and load functions of time f(t) with exact first and second derivatives.

Each function is an `equinox.Module` whose parameters are differentiable leaves. Calling it with
a time `t` (scalar, s) returns `(f, df/dt, d2f/dt2)`. Several functions of one kind are stacked
along a leading axis by the model builder, and a stacked function returns arrays of shape (k,).
"""

import equinox as eqx
import jax
import jax.core
import jax.numpy as jnp
from jax.typing import ArrayLike
import numpy as np

from ._compile import jit
from ._custom_types import RealScalarLike


class AbstractFunction(eqx.Module):
    """A scalar function of time with exact derivatives."""

    def __call__(self, t: RealScalarLike) -> tuple[jax.Array, jax.Array, jax.Array]:
        """(f, df/dt, d2f/dt2) at time t (s); each (k,) for a stacked batch of k functions."""
        raise NotImplementedError

    def prepared(self) -> "AbstractFunction":
        """The function ready for repeated evaluation; only a `Spline` has anything to compute."""
        return self


class Constant(AbstractFunction):
    """f(t) = value."""

    value: jax.Array

    def __init__(self, value: ArrayLike = 0.0):
        self.value = jnp.asarray(value, dtype=float)

    def __call__(self, t: RealScalarLike) -> tuple[jax.Array, jax.Array, jax.Array]:
        zero = jnp.zeros_like(self.value)
        return self.value + 0.0 * t, zero, zero


class Linear(AbstractFunction):
    """f(t) = value + rate t."""

    value: jax.Array
    rate: jax.Array

    def __init__(self, value: ArrayLike = 0.0, rate: ArrayLike = 0.0):
        self.value = jnp.asarray(value, dtype=float)
        self.rate = jnp.asarray(rate, dtype=float)

    def __call__(self, t: RealScalarLike) -> tuple[jax.Array, jax.Array, jax.Array]:
        return self.value + self.rate * t, self.rate + 0.0 * t, jnp.zeros_like(self.rate * t)


class Sine(AbstractFunction):
    """f(t) = offset + amplitude sin(omega t + phase)."""

    amplitude: jax.Array
    omega: jax.Array
    phase: jax.Array
    offset: jax.Array

    def __init__(self, amplitude: ArrayLike = 1.0, omega: ArrayLike = 1.0, phase: ArrayLike = 0.0, offset: ArrayLike = 0.0):
        self.amplitude = jnp.asarray(amplitude, dtype=float)
        self.omega = jnp.asarray(omega, dtype=float)
        self.phase = jnp.asarray(phase, dtype=float)
        self.offset = jnp.asarray(offset, dtype=float)

    def __call__(self, t: RealScalarLike) -> tuple[jax.Array, jax.Array, jax.Array]:
        arg = self.omega * t + self.phase
        s, c = jnp.sin(arg), jnp.cos(arg)
        a, w = self.amplitude, self.omega
        return self.offset + a * s, a * w * c, -a * w * w * s


def _solve_tridiagonal(lower, diag, upper, rhs):
    """x (k,) of the tridiagonal system lower_i x_{i-1} + diag_i x_i + upper_i x_{i+1} = rhs_i
    (lower_0 and upper_{k-1} unused), by the Thomas algorithm: no pivoting, so the system must
    be diagonally dominant. Plain array operations in a scan (no LAPACK call, see `_square.py`)."""

    def forward(carry, row):
        c_prev, d_prev = carry
        a, b, c, d = row
        denom = b - a * c_prev
        c_new, d_new = c / denom, (d - a * d_prev) / denom
        return (c_new, d_new), (c_new, d_new)

    zero = jnp.zeros((), rhs.dtype)
    _, (c, d) = jax.lax.scan(forward, (zero, zero), (lower, diag, upper, rhs))

    def backward(x_next, row):
        c_i, d_i = row
        x = d_i - c_i * x_next
        return x, x

    _, x = jax.lax.scan(backward, zero, (c, d), reverse=True)
    return x


@jit  # called eagerly when a model is built: one compiled program per knot count, not a scan traced per call
def _not_a_knot_second_derivatives(t, y):
    """Second derivatives (n,) at the knots of the not-a-knot cubic spline through (t, y).

    Interior rows are the usual continuity of the first derivative, h_{i-1} M_{i-1} +
    2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (s_i - s_{i-1}); the end conditions (third derivative
    continuous at the second and second-last knots) give M_0 and M_{n-1} from their neighbours.
    Substituting them leaves a strictly diagonally dominant tridiagonal system in M_1..M_{n-2},
    solved in O(n). For n = 3 the spline is the parabola through the three points.
    """
    n = t.shape[0]
    if n == 2:
        return jnp.zeros_like(y)
    h = jnp.diff(t)
    rhs = 6.0 * jnp.diff(jnp.diff(y) / h)
    if n == 3:
        return jnp.full(3, rhs[0] / (3.0 * (h[0] + h[1])))
    lower, diag, upper = h[:-1], 2.0 * (h[:-1] + h[1:]), h[1:]
    # M_0 = ((h0 + h1) M_1 - h0 M_2) / h1 and its mirror at the last knot
    h0, h1, a, b = h[0], h[1], h[-2], h[-1]
    diag = diag.at[0].add(h0 * (h0 + h1) / h1).at[-1].add(b * (a + b) / a)
    upper = upper.at[0].add(-h0 * h0 / h1)
    lower = lower.at[-1].add(-b * b / a)
    inner = _solve_tridiagonal(lower, diag, upper, rhs)
    first = ((h0 + h1) * inner[0] - h0 * inner[1]) / h1
    last = ((a + b) * inner[-1] - b * inner[-2]) / a
    return jnp.concatenate([first[None], inner, last[None]])


class Spline(AbstractFunction):
    """Not-a-knot cubic spline through samples `(t, values)`, with exact derivatives.

    `t` (nknots,) s, strictly increasing; `values` (nknots,). Outside [t[0], t[-1]] the end
    segments' cubics are extended. The knot second derivatives `m2` are derived data: analyses
    recompute them from `values` (see `prepared`), so `values` and `t` are the leaves to fit.
    """

    t: jax.Array
    values: jax.Array
    m2: jax.Array | None = None

    def __init__(self, t: ArrayLike, values: ArrayLike, m2: jax.Array | None = None):
        self.t = jnp.asarray(t, dtype=float)
        self.values = jnp.asarray(values, dtype=float)
        self.m2 = m2

    def prepared(self) -> "Spline":
        """The same spline with its knot second derivatives computed from `t` and `values`."""
        if self.values.ndim == 2:
            m2 = jax.vmap(_not_a_knot_second_derivatives)(self.t, self.values)
        else:
            m2 = _not_a_knot_second_derivatives(self.t, self.values)
        return Spline(self.t, self.values, m2)

    def __call__(self, t: RealScalarLike) -> tuple[jax.Array, jax.Array, jax.Array]:
        spline = self if self.m2 is not None else self.prepared()
        if spline.values.ndim == 2:
            return jax.vmap(_evaluate_spline, in_axes=(0, 0, 0, None))(spline.t, spline.values, spline.m2, t)
        return _evaluate_spline(spline.t, spline.values, spline.m2, t)


@jit
def _evaluate_spline(knots, y, m2, t):
    n = knots.shape[0]
    i = jnp.clip(jnp.searchsorted(knots, t, side="right") - 1, 0, n - 2)
    t0, t1 = knots[i], knots[i + 1]
    h = t1 - t0
    a, b = t1 - t, t - t0
    m0, m1 = m2[i], m2[i + 1]
    c0 = y[i] / h - m0 * h / 6.0
    c1 = y[i + 1] / h - m1 * h / 6.0
    f = m0 * a**3 / (6 * h) + m1 * b**3 / (6 * h) + c0 * a + c1 * b
    fd = -m0 * a**2 / (2 * h) + m1 * b**2 / (2 * h) - c0 + c1
    fdd = (m0 * a + m1 * b) / h
    return f, fd, fdd


class PiecewiseLinear(AbstractFunction):
    """Linear interpolation of samples `(t, values)`, extended with the end values: a measured
    signal such as a ground reaction applied as it was sampled. `t` (n,) s increasing, `values`
    (n,). The first derivative is the segment's slope, the second is zero."""

    t: jax.Array
    values: jax.Array

    def __init__(self, t: ArrayLike, values: ArrayLike):
        self.t = jnp.asarray(t, dtype=float)
        self.values = jnp.asarray(values, dtype=float)

    def __call__(self, t: RealScalarLike) -> tuple[jax.Array, jax.Array, jax.Array]:
        f = jnp.interp(t, self.t, self.values)
        i = jnp.clip(jnp.searchsorted(self.t, t, side="right") - 1, 0, self.t.shape[0] - 2)
        slope = (self.values[i + 1] - self.values[i]) / (self.t[i + 1] - self.t[i])
        return f, slope, jnp.zeros_like(f)


def prepare_functions(tree):
    """Replace every `Spline` in a pytree by its prepared form (done once per analysis)."""
    return jax.tree_util.tree_map(
        lambda x: x.prepared() if isinstance(x, Spline) else x, tree, is_leaf=lambda x: isinstance(x, Spline)
    )


def stack_functions(functions):
    """Stack functions of one kind (and equal knot counts) into one batched function. Concrete
    leaves are stacked on the host (an eager `jnp.stack` compiles a program for every new
    shape, which for sampled functions means every new trial length); traced ones with `jnp`."""

    def stack(*xs):
        if any(isinstance(x, jax.core.Tracer) for x in xs):
            return jnp.stack(xs)
        return jnp.asarray(np.stack([np.asarray(x) for x in xs]))

    return jax.tree_util.tree_map(stack, *functions)


def function_signature(function):
    """Grouping key: functions with equal keys can be stacked."""
    shape = tuple(function.t.shape) if isinstance(function, (Spline, PiecewiseLinear)) else ()
    return (type(function).__name__, shape)
