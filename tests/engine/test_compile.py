"""jaxmbd.jit: jax.jit with jaxmbd's compile options at top level, an ordinary jitted function
inside another trace; results equal to plain jax.jit's to round-off, and equal at LLVM's default
optimisation level and at level 0 (at which the default suite compiles)."""

import functools
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd._compile import CPU_OPTIONS

FOUR_BAR = jaxmbd.models.four_bar()


@functools.cache
def _solution():
    """The four-bar's kinematic run, made when a test first needs it (not at collection, which
    every worker does for every file)."""
    return jaxmbd.kinematics(FOUR_BAR, 0.2, 1e-2)


def _margins(scale):
    """Smallest singular values (ns,) of Phi_q along the four-bar's motion, times `scale`: a
    jaxmbd.jit program of the engine (smallest_singular_values) inside the caller's trace."""
    sol = _solution()
    return scale * jaxmbd.smallest_singular_values(FOUR_BAR, sol.t, sol.q)


def test_compiler_options_are_accepted_by_this_backend():
    options = jaxmbd.compiler_options()
    assert options in ({}, CPU_OPTIONS) if jax.default_backend() == "cpu" else options == {}
    assert float(jax.jit(lambda x: 2.0 * x, compiler_options=options)(1.5)) == 3.0


def test_top_level_nested_and_plain_jit_agree():
    scales = jnp.linspace(1.0, 2.0, 3)
    sol = _solution()
    top_level = np.asarray(jaxmbd.smallest_singular_values(FOUR_BAR, sol.t, sol.q))  # with the options
    plain = np.asarray(jax.jit(jax.vmap(_margins))(scales))  # options cannot apply to the nested program
    tuned = np.asarray(jaxmbd.jit(jax.vmap(_margins))(scales))
    np.testing.assert_allclose(tuned, plain, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(plain, scales[:, None] * top_level[None], rtol=1e-12, atol=1e-15)
    assert np.all(top_level > 0.05), "a four-bar far from locking"


def test_wraps_the_function():
    assert jaxmbd.smallest_singular_values.__doc__.startswith("Smallest singular value")
    assert jaxmbd.jit(_margins).__name__ == "_margins"


RUNS = textwrap.dedent("""
    import sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import jaxmbd
    sol = jaxmbd.simulate(jaxmbd.models.double_pendulum(), 1.0, 1e-3)
    kin = jaxmbd.kinematics(jaxmbd.models.four_bar(), 1.0, 1e-2)
    np.savez(sys.argv[1], q=sol.q, reactions=sol.reactions, torque=kin.driver_reactions, kq=kin.q)
""")


@pytest.mark.slow  # two new processes (20 s); the default suite itself runs at level 0, the slow set at the default level
def test_results_do_not_depend_on_the_backend_optimisation_level(tmp_path):
    """The default suite compiles at LLVM level 0 (tests/conftest.py); the default level gives
    the same pendulum motion and reactions and four-bar torque to round-off (measured 5e-14). Slow (two new processes); the default
    `test_top_level_nested_and_plain_jit_agree` keeps the check that compile options change
    results by round-off only."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    levels = {}
    for name, flags in (("default", None), ("level 0", "--xla_backend_optimization_level=0")):
        path = tmp_path / f"{name}.npz"
        subprocess.run([sys.executable, "-c", RUNS, str(path)], env=env if flags is None else {**env, "XLA_FLAGS": flags}, check=True)
        levels[name] = np.load(path)
    for key in ("q", "reactions", "torque", "kq"):
        a, b = levels["default"][key], levels["level 0"][key]
        np.testing.assert_allclose(b, a, rtol=1e-11, atol=1e-11 * np.abs(a).max(), err_msg=key)
