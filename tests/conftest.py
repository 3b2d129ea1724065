"""Test-wide configuration and the fixtures shared by every layer's tests.

JAX runs in double precision (the tolerances assume float64) and refuses implicit rank
promotion, so a shape mistake raises instead of broadcasting silently. The command line's
program caches (`$XDG_CACHE_HOME/jaxmbd`) go to a fresh folder of this run, never to the user's
cache, so every run compiles from scratch as on a new machine.

The default suite (`-m 'not slow'`, the addopts) compiles with LLVM's optimisation level 0
(`XLA_FLAGS=--xla_backend_optimization_level=0`, added here unless XLA_FLAGS already sets a
level): the same XLA programs, cheaper machine code. Most of the suite's time is compilation;
docs/architecture.md gives the measured saving. Results differ from the default level by round-off
only (a slow test in `tests/engine/test_compile.py` checks it in new processes); the slow set and the benchmarks
run at the default level. Helpers live in the
`tests/helpers/` package (`helpers.paths`, `helpers.references`, `helpers.opensim_cases`,
`helpers.oracle`); this folder is on `sys.path` so that `import helpers` works from any rootdir.
"""

import atexit
import functools
import os
import shutil
import sys
import tempfile

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="jaxmbd-test-cache-")
atexit.register(shutil.rmtree, os.environ["XDG_CACHE_HOME"], ignore_errors=True)
sys.path.insert(0, os.path.dirname(__file__))

from jaxmbd.models import ZOO
from helpers.oracle import opensim_or_skip
from helpers.paths import SHARED, SHARED_ABSENT


FAST_COMPILE = "--xla_backend_optimization_level=0"


def pytest_configure(config):
    """The default suite compiles at LLVM level 0 (see the module docstring); set before any
    test module is imported, so before JAX creates its CPU client."""
    flags = os.environ.get("XLA_FLAGS", "")
    if config.option.markexpr == "not slow" and "xla_backend_optimization_level" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {FAST_COMPILE}".strip()


@pytest.fixture(scope="session")
def shared_datasets():
    """The shared gait data folder (`../shared/datasets`), or a skip with the one reason `SHARED_ABSENT`."""
    if not SHARED.is_dir():
        pytest.skip(SHARED_ABSENT)
    return SHARED


@pytest.fixture(scope="session")
def opensim():
    """The OpenSim 4.6 module (the oracle), or a skip saying how to install it."""
    return opensim_or_skip()


@pytest.fixture(scope="session")
def zoo():
    """`zoo(name)`: the model `name` of `jaxmbd.models.ZOO` with its default parameters, built once
    per session (models are immutable; runs of equal models share their compiled code)."""
    return functools.cache(lambda name: ZOO[name]())
