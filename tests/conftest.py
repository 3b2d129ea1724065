"""Test-wide JAX configuration: double precision everywhere (the tolerances assume float64)."""

import os
import sys

import jax

jax.config.update("jax_enable_x64", True)

# tests/ on the path so that `import references` and `import helpers` work from any rootdir.
sys.path.insert(0, os.path.dirname(__file__))
