"""`jaxmbd inverse-dynamics`, called in-process through `jaxmbd.cli.main`."""

import json
import os

import numpy as np
import pytest

from jaxmbd.biomech import csu_leg
from jaxmbd.cli import main
from jaxmbd.datasets import read_storage

from helpers.paths import CSU, SHARED, SUBJECT01, needs_shared

CSU_REFERENCE = str(CSU / "refresults_leg2d.tsv")
OPENSIM = str(SUBJECT01)


def _error(capsys, argv):
    """Exit code and stderr of a failing command line (argparse errors exit via SystemExit)."""
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    return code, capsys.readouterr().err


def test_csu_end_to_end(tmp_path, monkeypatch):
    if os.path.isdir(SHARED):  # the lab's reference is found in the offline mirror
        monkeypatch.setenv("JAXMBD_DATA_MIRROR", str(SHARED))
    out = tmp_path / "csu"
    assert main(["inverse-dynamics", "--trial", "csu", "--refresults-settings", "--out", str(out)]) == 0
    with open(out / "inverse_dynamics_csu.csv") as f:
        header = f.readline().strip().split(",")
    assert header == ["time_s", *csu_leg.COLUMNS]
    data = np.loadtxt(out / "inverse_dynamics_csu.csv", delimiter=",", skiprows=1)
    assert data.shape == (301, 16) and np.all(np.isfinite(data))
    np.testing.assert_allclose(data[[0, -1], 0], [7.0, 10.0])
    report = json.loads((out / "report.json").read_text())
    assert report["form"] == "csu" and report["mass_kg"] == 67.2 and report["cutoff_hz"] == csu_leg.REFERENCE_CUTOFF
    if os.path.isfile(CSU_REFERENCE):  # the shared reference is found by default
        assert (out / "inverse_dynamics_csu.png").stat().st_size > 1000
        for joint in ("hip", "knee", "ankle"):
            assert report["comparison"][f"{joint}_moment_Nm_per_kg"]["r"] >= 0.99


def test_csu_data_file_and_mass(tmp_path):
    from jaxmbd.datasets import embedded_path

    data = str(embedded_path().joinpath("rawdata.txt"))
    out = tmp_path / "csu"
    assert main(["inverse-dynamics", "--trial", "csu", "--data", data, "--mass", "70", "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["mass_kg"] == 70.0 and report["cutoff_hz"] == 6.0 and "comparison" not in report


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--grf", "g.mot", "--model", "m.osim"], "--ik required"),
        (["--ik", "i.mot"], "--model required"),
        (["--trial", "csu", "--ik", "i.mot"], "--ik cannot be used with --trial csu"),
        (["--trial", "csu", "--setup", "s.xml"], "--setup cannot be used with --trial csu"),
        (["--ik", "i.mot", "--grf", "g.mot", "--model", "m.osim", "--data", "d.txt"], "--data goes with --trial csu"),
        (["--trial", "csu", "--mass", "-3"], "--mass must be positive"),
        (["--trial", "csu", "--data", "no/such/rawdata.txt"], "no such file"),
        (["--ik", "no.mot", "--grf", "no.mot", "--model", "no.osim"], "no such file"),
        (["--setup", "no/such/setup.xml"], "no such file"),
    ],
)
def test_argument_errors(tmp_path, capsys, argv, message):
    code, err = _error(capsys, ["inverse-dynamics", *argv, "--out", str(tmp_path / "o")])
    assert code == 2
    assert err.startswith("jaxmbd: error: ") and message in err and err.count("\n") == 1


def test_missing_out_is_a_usage_error(capsys):
    code, err = _error(capsys, ["inverse-dynamics", "--trial", "csu"])
    assert code == 2 and "--out" in err


@needs_shared
def test_opensim_form_against_opensim_id(tmp_path):
    """OpenSim's subject01 walk over the right stride, against OpenSim's own ID of the same files."""
    f = lambda name: os.path.join(OPENSIM, name)
    out = tmp_path / "id"
    argv = ["inverse-dynamics", "--ik", f("subject01_walk_IK.mot"), "--external-loads", f("subject01_walk_grf.xml"),
            "--model", f("subject01.osim"), "--t0", "0.618", "--t1", "1.853", "--reference", f("subject01_walk_ID.sto"),
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    sto = read_storage(out / "inverse_dynamics.sto")
    assert sto.columns == read_storage(f("subject01_walk_ID.sto")).columns and sto.in_degrees is False
    np.testing.assert_allclose(sto.time[[0, -1]], [0.616667, 1.85], atol=1e-5)  # OpenSim's findIndex: the sample at or before t0
    with open(out / "inverse_dynamics.csv") as fh:
        header = fh.readline().strip().split(",")
    assert header[0] == "time_s" and "hip_flexion_r_moment_Nm" in header and "pelvis_tx_force_N" in header
    report = json.loads((out / "report.json").read_text())
    for c, stats in report["comparison"].items():
        assert stats["r"] >= 0.99999 and stats["rms_rel"] <= 1e-4, (c, stats)
    assert report["warnings"] == [] and report["angle_unit_from"] == "the header's inDegrees"
    for png in ("inverse_dynamics_moments.png", "inverse_dynamics_forces.png"):
        assert (out / png).stat().st_size > 1000
