"""The XLA compile options of jaxmbd's programs, and `jit`: `jax.jit` with them.

On the CPU backend, XLA hands elementwise and reduction fusions to YNNPACK by default. The
engine's arrays are small (a 9 x 9 Phi_q per design), and XLA's own loop emitter runs them
faster: on a 2-core x86-64 machine (jaxlib 0.10.2) a vmapped four-bar kinematic sweep of 256
designs ran 1.5x faster and compiled 1.3x faster with only dots left to YNNPACK, the seed 000
knee sweep 1.8x, a batch of 1024 double pendulums 1.5x; a single run was unchanged or faster
(`benchmarks/bench_sweep.py` measures both). The option is used only where the backend is the
CPU and jaxlib knows it.
"""

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax._src.core
import jax.core

CPU_OPTIONS = {"xla_cpu_experimental_ynn_fusion_type": "LIBRARY_FUSION_TYPE_DOT"}


@functools.cache
def compiler_options() -> dict[str, str]:
    """XLA options jaxmbd compiles its own programs with: `CPU_OPTIONS` on the CPU backend of a
    jaxlib that accepts them, else {}. Pass them to your own `jax.jit` around jaxmbd calls
    (`jax.jit(f, compiler_options=jaxmbd.compiler_options())`) or use `jaxmbd.jit`."""
    if jax.default_backend() != "cpu":
        return {}
    try:
        jax.jit(lambda x: x + 1, compiler_options=CPU_OPTIONS).lower(1.0).compile()
    except jax.errors.JaxRuntimeError:
        return {}
    return dict(CPU_OPTIONS)


def _tracing(args) -> bool:
    """True inside a jit, vmap or grad trace (where XLA options cannot be set)."""
    clean = getattr(jax._src.core, "trace_state_clean", None)  # jax's own check, where it has one
    if clean is not None:
        return not clean()
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(args))


class jit:  # noqa: N801 (named as the jax.jit it stands for)
    """`jax.jit(fun, **kwargs)` compiled with `compiler_options()` where it is called at top
    level; inside another trace it is an ordinary jitted function, inlined into the outer
    program, whose own options apply. The options are chosen at the first call, so importing
    jaxmbd starts no backend. Attributes (`lower`, `trace`, ...) are those of the top-level
    jitted function."""

    def __init__(self, fun: Callable, **kwargs: Any):
        functools.update_wrapper(self, fun)
        self._plain = jax.jit(fun, **kwargs)
        self._fun, self._kwargs, self._tuned = fun, kwargs, None

    def _top_level(self):
        if self._tuned is None:
            options = compiler_options()
            self._tuned = jax.jit(self._fun, compiler_options=options, **self._kwargs) if options else self._plain
        return self._tuned

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        program = self._plain if _tracing((args, kwargs)) else self._top_level()
        return program(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self._top_level(), name)
