"""What importing jaxmbd costs: the command line and the biomechanics layer start without
importing diffrax or optimistix (about half a second), which only adaptive solvers need."""

import subprocess
import sys

import pytest

import jaxmbd

PROBE = """
import sys
import jaxmbd, jaxmbd.biomech, jaxmbd.cli
names = tuple(jaxmbd.SOLVERS)
fixed = jaxmbd.SOLVERS["rk4"]
print(",".join(sorted(m for m in ("diffrax", "optimistix") if m in sys.modules)))
"""


def test_import_and_fixed_step_solvers_do_not_import_diffrax():
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=120, check=True)
    assert done.stdout.strip() == "", f"imported at start-up: {done.stdout.strip()}"


def test_solver_table_names_and_values():
    assert tuple(jaxmbd.SOLVERS) == ("rk4", "gill", "tsit5", "dopri5", "dopri8", "kvaerno5")
    assert jaxmbd.SOLVERS["gill"] == jaxmbd.Gill()
    kvaerno = jaxmbd.SOLVERS["kvaerno5"]
    assert isinstance(kvaerno, jaxmbd.Adaptive) and type(kvaerno.solver).__name__ == "Kvaerno5"
    assert "implicit" not in type(jaxmbd.SOLVERS["tsit5"].solver).__name__.lower()
    assert type(kvaerno.diffrax_solver().root_finder).__name__ == "RateTestNewton"
    with pytest.raises(KeyError):
        jaxmbd.SOLVERS["euler"]
