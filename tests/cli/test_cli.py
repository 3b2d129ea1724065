"""The `jaxmbd` command line, called in-process through `jaxmbd.cli.main`."""

import csv
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from jaxmbd.cli import main
from jaxmbd.io import zoo_path

REPORT_KEYS = {"steps", "compile_s", "run_s", "max_constraint_violation", "integrator", "dt", "t1", "alpha", "beta",
               "nbody", "ndof", "status", "jax_version", "device"}


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.asarray(rows[1:], dtype=float)


def test_simulate_file_with_overrides(tmp_path):
    out, report = tmp_path / "pendulum.csv", tmp_path / "report.json"
    argv = ["simulate", str(zoo_path("pendulum")), "--t1", "0.5", "--dt", "0.01", "--integrator", "gill",
            "--alpha", "10", "--beta", "20", "--energy-tolerance", "1e-5", "--out", str(out), "--report", str(report)]
    assert main(argv) == 0
    header, data = read_csv(out)
    assert header == ["t", "rod.x", "rod.y", "rod.phi"]
    assert data.shape == (51, 4)
    assert data[0, 0] == 0.0 and data[-1, 0] == pytest.approx(0.5)
    np.testing.assert_allclose(np.diff(data[:, 0]), 0.01, rtol=1e-12)
    np.testing.assert_array_equal(data[0, 1:], [0.5, 0.0, 0.0])  # the file's q is already assembled
    assert data[-1, 2] < -0.3  # the horizontal rod falls
    r = json.loads(report.read_text())
    assert REPORT_KEYS <= set(r)
    assert (r["steps"], r["integrator"], r["alpha"], r["beta"], r["nbody"], r["ndof"]) == (50, "gill", 10.0, 20.0, 1, 1)
    assert r["status"] == "successful" and r["run_s"] > 0 and r["compile_s"] > 0
    assert r["max_constraint_violation"] < 1e-6
    # the stabilisation's fast modes at dt = 0.01 s: about 1e-6 of the energy scale, under the 1e-5 asked
    assert 1e-7 < r["energy_balance_max_J"] / r["energy_scale_J"] < r["energy_tolerance"] == 1e-5


def test_simulate_zoo_name_full_precision(tmp_path):
    out = tmp_path / "dp.csv"
    assert main(["simulate", "double-pendulum", "--t1", "0.2", "--dt", "0.01", "--out", str(out)]) == 0
    header, data = read_csv(out)
    assert header == ["t"] + [f"{b}.{c}" for b in ("rod1", "rod2") for c in ("x", "y", "phi")]
    assert data.shape == (21, 7)
    text = out.read_text().splitlines()[-1]
    assert all(repr(float(v)) == v for v in text.split(","))  # shortest round-trip float64 text


def test_outputs_into_new_folders(tmp_path):
    """README's main job writes into out/, which need not exist yet."""
    out, report = tmp_path / "out" / "dp.csv", tmp_path / "reports" / "dp.json"
    argv = ["simulate", "double-pendulum", "--t1", "0.2", "--dt", "0.01", "--out", str(out), "--report", str(report)]
    assert main(argv) == 0
    assert out.exists() and json.loads(report.read_text())["steps"] == 20


def test_kinematics_reactions(tmp_path):
    out, report = tmp_path / "sc.csv", tmp_path / "sc.json"
    argv = ["kinematics", "slider-crank", "--t1", "1", "--dt", "0.05", "--out", str(out), "--report", str(report)]
    assert main(argv) == 0
    header, data = read_csv(out)
    bodies = [f"{b}.{c}" for b in ("crank", "rod", "slider") for c in ("x", "y", "phi")]
    assert header == ["t", *bodies, "motor.reaction"]
    assert data.shape == (21, 11)
    assert data[0, 0] == 0.0 and data[-1, 0] == pytest.approx(1.0)
    np.testing.assert_allclose(data[:, 3], 0.3 + 2 * np.pi * data[:, 0], rtol=1e-12)  # the driven crank angle
    assert np.all(np.isfinite(data[:, -1])) and np.ptp(data[:, -1]) > 0
    r = json.loads(report.read_text())
    assert {"steps", "compile_s", "run_s", "max_constraint_violation", "ndof", "status"} <= set(r)
    assert r["steps"] == 20 and r["ndof"] == 0 and r["max_constraint_violation"] < 1e-10


def test_broken_model_exit_code(tmp_path, capsys):
    bad = tmp_path / "bad-model.toml"
    bad.write_text(zoo_path("pendulum").read_text().replace("mass = 1.0", 'mass = "one"'))
    out = tmp_path / "x.csv"
    assert main(["simulate", str(bad), "--t1", "1", "--dt", "0.1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("jaxmbd: error: ") and "bad-model.toml" in err and "mass" in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["kinematics", "pendulum", "--t1", "1", "--dt", "0.1"], "zero degrees of freedom"),
        (["simulate", "pendulum", "--t1", "1", "--dt", "0.3"], "whole number of steps"),
        (["simulate", "no-such-model", "--t1", "1", "--dt", "0.1"], "no-such-model: no such model file"),
    ],
)
def test_errors_exit_code(tmp_path, capsys, argv, message):
    assert main(argv + ["--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("jaxmbd: error: ") and message in err and err.count("\n") == 1


def test_help_lists_options(capsys):
    for argv, options in ((["--help"], ["simulate", "kinematics"]),
                          (["simulate", "--help"], ["--t1", "--dt", "--integrator", "--alpha", "--beta", "--out", "--report", "dopri8"]),
                          (["kinematics", "--help"], ["--t1", "--dt", "--out", "--report"])):
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 0
        help_text = capsys.readouterr().out
        assert all(o in help_text for o in options)


def test_bad_arguments_exit_code(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["simulate", "pendulum", "--t1", "1", "--dt", "0.1", "--out", "x.csv", "--integrator", "euler"])
    assert exit_info.value.code == 2


def test_console_script_installed():
    script = shutil.which("jaxmbd", path=os.path.dirname(sys.executable)) or shutil.which("jaxmbd")
    assert script, "the jaxmbd console script is not installed"
    done = subprocess.run([script, "simulate", "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "--integrator" in done.stdout
