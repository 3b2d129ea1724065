"""Time integrators for `simulate`: fixed-step RK4 and Runge-Kutta-Gill, and `Adaptive`, the
adaptor for diffrax's adaptive and stiff solvers; `SOLVERS` maps the names that the command line
and the sweep configurations use to solver objects.

A solver is a small frozen module of Python numbers: `simulate` compiles once per distinct
solver value (they are static under `jax.jit`), and two equal solvers share the compiled run.
"""

import functools
import math
from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp

from ._checks import check_positive
from ._custom_types import RealScalarLike

#: A state pytree (arrays of any shape), or the diagnostics an integrator passes through.
PyTree = Any
#: The right-hand side of the state equation: rhs(t, y) -> (dy/dt, diagnostics).
Rhs = Callable[[RealScalarLike, PyTree], tuple[PyTree, PyTree]]

_S2 = math.sqrt(0.5)

if TYPE_CHECKING:
    import diffrax


def _tree(f, *trees):
    return jax.tree.map(f, *trees)


@functools.cache
def rate_test_newton() -> type:
    """The `optimistix.Newton` subclass that `Adaptive` gives implicit diffrax solvers (built on
    first use, so that importing jaxmbd does not import diffrax and optimistix)."""
    import optimistix

    class RateTestNewton(optimistix.Newton):
        """Newton's method stopped by the rate test of Hairer and Wanner (IV.8): done when the error
        still left, |dy| rate / (1 - rate) (dy the last correction, rate its ratio to the one before,
        in units of atol + rtol |y|), is below `kappa`; failed when rate > 2 (divergence) or after the
        caller's step limit.

        optimistix.Newton (0.1.0) stops every iteration that has not passed the test at its second
        correction and calls it diverged, so an implicit step whose Newton iteration needs three
        corrections is rejected; diffrax's VeryChord (0.7.2) does the same."""

        def terminate(self, fn, y, args, options, state, tags):
            del fn, y, args, options, tags
            rate = state.diffsize / state.diffsize_prev
            remaining = state.diffsize * rate / (1 - rate)
            small = state.diffsize < 10.0 ** (2 - jnp.finfo(state.diffsize.dtype).precision)
            converged = small | ((remaining > 0) & (remaining < self.kappa))
            diverged = (state.step >= 2) & ~converged & (~jnp.isfinite(rate) | (rate > 2))
            done = (state.step >= 2) & converged
            result = optimistix.RESULTS.where(diverged, optimistix.RESULTS.nonlinear_divergence, state.result)
            return done | diverged | (state.result != optimistix.RESULTS.successful), result

    return RateTestNewton


class AbstractSolver(eqx.Module):
    """A time integrator that `jaxmbd.simulate` accepts as `solver=`."""


class AbstractFixedStep(AbstractSolver):
    """A fixed-step explicit Runge-Kutta method run in a `lax.scan`, one step of `dt` per
    iteration. Options of the loop (fields declared here once, with their defaults, as diffrax's
    `AbstractRungeKutta` declares `scan_kind`):

    - `project`: project q and qd back onto the constraints after each step (least-norm
      corrections; default False: Baumgarte stabilisation alone).
    - `checkpoint`: recompute each save interval in the backward pass (`jax.checkpoint`), so
      reverse-mode memory grows with the number of saves, not of steps (default True).
    - `unroll`: steps unrolled per loop iteration (speed only, default 1).
    - `stage_loop`: run the stages after the first as a `lax.scan` over the rows of `STAGES`,
      so that the right-hand side is compiled twice per step instead of four times (default
      False: the stages unrolled). For forward-mode Jacobians: the swing fits' programs compiled
      in 18 s instead of 27 s. Forward runs are up to 10 % slower and reverse-mode gradients
      about 2.5x slower (2-core CPU, jaxlib 0.10.2). Both forms read the same table and agree
      to rounding.

    A step is k1 = f(t, y), then for each row (c, a, b) of `STAGES` the stage
    k = f(t + c h, y + h (b k_prevprev + a k_prev)), and the step's end
    y + (h / 6) (w1 k1 + w2 k2 + w3 k3 + w4 k4) with (w1, ..., w4) = `SIXTHS`.
    """

    project: bool = False
    checkpoint: bool = True
    unroll: int = 1
    stage_loop: bool = False

    #: Rows (c, a, b) of the stages after the first (see the class docstring).
    STAGES: ClassVar[tuple[tuple[float, float, float], ...]]
    #: The stages' weights in the step, in sixths of h.
    SIXTHS: ClassVar[tuple[float, float, float, float]]

    def __check_init__(self):
        check_positive(type(self).__name__, unroll=self.unroll)
        if not isinstance(self.unroll, int):
            raise ValueError(f"{type(self).__name__}: unroll must be a positive integer, got {self.unroll!r}")
        if not isinstance(self.stage_loop, bool):
            raise ValueError(f"{type(self).__name__}: stage_loop must be True or False, got {self.stage_loop!r}")

    def step(self, rhs: Rhs, t: RealScalarLike, y: PyTree, h: RealScalarLike) -> tuple[PyTree, PyTree]:
        """(y after one step of h s from (t, y), the diagnostics of `rhs` at (t, y)), with
        rhs(t, y) -> (dy/dt, diagnostics) over pytree states y."""
        k1, diagnostics = rhs(t, y)
        weighted = _tree(lambda k: self.SIXTHS[0] * k, k1)
        if self.stage_loop:
            weighted = self._stage_scan(rhs, t, y, h, k1, weighted)
        else:
            k_prev, k_prevprev = k1, None
            for (c, a, b), w in zip(self.STAGES, self.SIXTHS[1:]):
                if b == 0.0:  # as written for the method: no term of k_prevprev
                    stage_y = _tree(lambda y0, kp: y0 + h * (a * kp), y, k_prev)
                else:
                    stage_y = _tree(lambda y0, kpp, kp: y0 + h * (b * kpp + a * kp), y, k_prevprev, k_prev)
                k, _ = rhs(t + c * h, stage_y)
                weighted = _tree(lambda s, k_: s + w * k_, weighted, k)
                k_prev, k_prevprev = k, k_prev
        return _tree(lambda y0, s: y0 + (h / 6) * s, y, weighted), diagnostics

    def _stage_scan(self, rhs: Rhs, t, y, h, k1, weighted):
        """`weighted` plus the weighted stages after the first, in a `lax.scan` over the rows of
        `STAGES` (where b is 0, b k_prevprev adds 0)."""

        def stage(carry, row):
            k_prev, k_prevprev, total = carry
            c, a, b, w = row[0], row[1], row[2], row[3]
            k, _ = rhs(t + c * h, _tree(lambda y0, kpp, kp: y0 + h * (b * kpp + a * kp), y, k_prevprev, k_prev))
            return (k, k_prev, _tree(lambda s, k_: s + w * k_, total, k)), None

        rows = jnp.asarray([(*row, w) for row, w in zip(self.STAGES, self.SIXTHS[1:])], dtype=jnp.result_type(float))
        (_, _, weighted), _ = jax.lax.scan(stage, (k1, _tree(jnp.zeros_like, k1), weighted), rows)
        return weighted


class RK4(AbstractFixedStep):
    """The classical fourth-order Runge-Kutta method, fixed step."""

    STAGES = ((0.5, 0.5, 0.0), (0.5, 0.5, 0.0), (1.0, 1.0, 0.0))
    SIXTHS = (1.0, 2.0, 2.0, 1.0)


class Gill(AbstractFixedStep):
    """The Runge-Kutta-Gill method (Gill 1951, as in seed 000): fourth order, fixed step."""

    STAGES = ((0.5, 0.5, 0.0), (0.5, 1 - _S2, -0.5 + _S2), (1.0, 1 + _S2, -_S2))
    SIXTHS = (1.0, 2 - 2 * _S2, 2 + 2 * _S2, 1.0)


class Adaptive(AbstractSolver):
    """Any diffrax solver with a PID step-size controller: `Adaptive(diffrax.Tsit5())`,
    `Adaptive(diffrax.Kvaerno5(), rtol=1e-10, atol=1e-10)` for stiff, well-damped springs and
    contacts.

    One adaptor rather than a jaxmbd class per diffrax solver: every diffrax solver (explicit or
    implicit, of any order) works without a wrapper to keep in step with diffrax, and the options
    that only adaptive stepping has live on the object that uses them.

    **Arguments:**
    - `solver`: a `diffrax.AbstractSolver`. An implicit one runs full Newton (`RateTestNewton`,
      with the step's `rtol` and `atol`) in place of its own root finder, whose convergence
      test rejects every step that needs a third Newton correction, so that on a stiff spring
      the step size collapses and the run ends out of steps.
    - `rtol`, `atol`: tolerances of the step-size controller.
    - `max_steps`: the run fails with status `max_steps_reached` after this many steps.

    `dt` of `simulate` is the first step and, with `save_every`, sets the saved times.
    """

    solver: "diffrax.AbstractSolver"
    rtol: float = 1e-8
    atol: float = 1e-8
    max_steps: int = 100_000

    def __check_init__(self):
        import diffrax

        if not isinstance(self.solver, diffrax.AbstractSolver):
            raise ValueError(f"Adaptive: solver must be a diffrax solver such as diffrax.Tsit5(), got {self.solver!r}")
        check_positive("Adaptive", rtol=self.rtol, atol=self.atol, max_steps=self.max_steps)
        if not isinstance(self.max_steps, int):
            raise ValueError(f"Adaptive: max_steps must be a positive integer, got {self.max_steps!r}")

    def diffrax_solver(self) -> "diffrax.AbstractSolver":
        """The diffrax solver to run: `solver`, with the Newton root finder if implicit."""
        import diffrax

        if not isinstance(self.solver, diffrax.AbstractImplicitSolver):
            return self.solver
        newton = rate_test_newton()(rtol=self.rtol, atol=self.atol, cauchy_termination=False)
        return eqx.tree_at(lambda s: s.root_finder, self.solver, newton)


class _SolverTable(Mapping[str, AbstractSolver]):
    """Name -> solver, building the diffrax ones on first access (importing diffrax costs
    about half a second, which a command or a fit that never steps adaptively need not pay)."""

    _FIXED = {"rk4": RK4, "gill": Gill}
    _ADAPTIVE = ("tsit5", "dopri5", "dopri8", "kvaerno5")

    def __getitem__(self, name: str) -> AbstractSolver:
        if name in self._FIXED:
            return self._FIXED[name]()
        if name in self._ADAPTIVE:
            return _adaptive(name)
        raise KeyError(name)

    def __iter__(self) -> Iterator[str]:
        return iter((*self._FIXED, *self._ADAPTIVE))

    def __len__(self) -> int:
        return len(self._FIXED) + len(self._ADAPTIVE)

    def __repr__(self) -> str:
        return f"SOLVERS({', '.join(self)})"


@functools.cache
def _adaptive(name: str) -> "Adaptive":
    import diffrax

    return Adaptive({"tsit5": diffrax.Tsit5, "dopri5": diffrax.Dopri5, "dopri8": diffrax.Dopri8, "kvaerno5": diffrax.Kvaerno5}[name]())


#: Name -> solver with its default options, for the command line (`--integrator`), the sweep
#: configurations (`integrator = "rk4"`) and the fits. A read-only mapping; equal names give
#: equal solvers.
SOLVERS: Mapping[str, AbstractSolver] = _SolverTable()


def solver_named(name: str) -> AbstractSolver:
    """`SOLVERS[name]`; `ValueError` listing the names for an unknown one."""
    if name not in SOLVERS:
        raise ValueError(f"unknown integrator {name!r}; choose one of {tuple(SOLVERS)}")
    return SOLVERS[name]
