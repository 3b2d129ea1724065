"""The gait-data readers' input checks: the NaN policy, huge values, marker scale against the
declared unit, truncated C3D and malformed OpenSim files, each an error naming the file, line
and field; the embedded and shared trials read clean; the registry verifies every file it holds."""

import warnings

import numpy as np
import pytest

from jaxmbd import datasets as ds

from helpers import write_file
from helpers.paths import CSU as CSU_FOLDER
from helpers.paths import SUBJECT01 as S01
from helpers.paths import needs_shared

CSU = CSU_FOLDER / "rawdata.txt"

STO = "t\nversion=1\ninDegrees=yes\nendheader\ntime\tknee_angle_r\tground_force_vy\n0\t1.0\t700\n0.01\t2.0\t710\n0.02\t3.0\t720\n"
TRC_HEAD = ("PathFileType\t4\t(X/Y/Z)\tw.trc\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
            "100\t100\t3\t3\t{unit}\t100\t1\t3\nFrame#\tTime\tA\t\t\tB\t\t\tC\nX1\tY1\tZ1\tX2\tY2\tZ2\tX3\tY3\tZ3\n")  # fmt: skip


def _trc(tmp_path, unit, scale):
    rows = [f"{i + 1}\t{i * 0.01}\t" + "\t".join(f"{v * scale:.6g}" for v in (1.0, 1.7, 0.1, 1.2, 0.1, 0.1, 1.1, 0.9, 0.2)) for i in range(3)]
    p = tmp_path / "w.trc"
    p.write_text(TRC_HEAD.format(unit=unit) + "\n".join(rows) + "\n")
    return p


@pytest.mark.parametrize("cell, reason", [("NaN", "NaN"), ("1e308", "beyond"), ("-2e6", "beyond"), ("inf", "not finite")])
def test_storage_refuses_nan_and_huge_cells(tmp_path, cell, reason):
    p = write_file(tmp_path, "a.sto", STO.replace("\t710", f"\t{cell}"))
    with pytest.raises(ds.DataFormatError, match=reason) as e:
        ds.read_storage(p)
    assert e.value.line == 7 and e.value.field == "ground_force_vy" and "a.sto" in str(e.value)


def test_grf_nan_cell_is_an_error_naming_line_and_column(tmp_path):
    text = "g\nversion=1\nendheader\ntime\tground_force_vx\tground_force_vy\tground_force_vz\tground_force_px\tground_force_py\tground_force_pz\n"
    text += "0\t1\t700\t0\t0.1\t0\t0\n0.01\tNaN\t700\t0\t0.1\t0\t0\n"
    with pytest.raises(ds.DataFormatError) as e:
        ds.read_grf(write_file(tmp_path, "g.mot", text))
    assert (e.value.line, e.value.field) == (6, "ground_force_vx")


def test_trc_metres_declared_on_millimetre_data_is_refused(tmp_path):
    with pytest.raises(ds.DataFormatError, match="spread") as e:
        ds.read_trc(_trc(tmp_path, "m", 1000.0))
    assert e.value.field == "Units" and e.value.line == 3
    assert ds.read_trc(_trc(tmp_path, "mm", 1000.0)).positions.shape == (3, 3, 3)


def test_trc_centimetres_declared_on_millimetre_data_is_refused_by_the_spread(tmp_path):
    with pytest.raises(ds.DataFormatError, match="spread"):
        ds.read_trc(_trc(tmp_path, "cm", 1000.0 * 0.9))


def test_trc_millimetres_declared_on_metre_data_warns(tmp_path):
    with pytest.warns(ds.DataWarning, match="spread"):
        ds.read_trc(_trc(tmp_path, "mm", 1.0))


def test_trc_missing_marker_cells_stay_nan(tmp_path):
    p = _trc(tmp_path, "mm", 1000.0)
    lines = p.read_text().splitlines()
    cells = lines[6].split("\t")
    cells[2:5] = ["", "", ""]
    lines[6] = "\t".join(cells)
    p.write_text("\n".join(lines) + "\n")
    assert np.isnan(ds.read_trc(p).positions[1, 0]).all()


CSU_TEXT = ("% TimeStamp\tA.PosX\tA.PosY\tB.PosX\tB.PosY\tFP2.ForX\tFP2.ForY\tFP2.MomZ\n"
            "0.00\t0.1\t1.0\t0.2\t0.5\t10\t500\t100\n0.01\tNaN\tNaN\t0.2\t0.5\t10\t{fy}\t100\n0.02\t0.1\t1.0\t0.2\t0.5\t10\t500\t100\n")  # fmt: skip


def test_csu_nan_marker_is_missing_but_nan_force_is_an_error(tmp_path):
    trial = ds.read_csu(write_file(tmp_path, "r.txt", CSU_TEXT.format(fy="500")))
    assert np.isnan(trial.markers[1, 0]).all() and trial.header["missing_values"] == "2"
    with pytest.raises(ds.DataFormatError) as e:
        ds.read_csu(write_file(tmp_path, "r.txt", CSU_TEXT.format(fy="NaN")))
    assert (e.value.line, e.value.field) == (3, "FP2.ForY")


def test_csu_huge_value_and_markers_in_millimetres_are_refused(tmp_path):
    with pytest.raises(ds.DataFormatError, match="beyond"):
        ds.read_csu(write_file(tmp_path, "r.txt", CSU_TEXT.format(fy="1e308")))
    mm = CSU_TEXT.format(fy="500").replace("0.1\t1.0\t0.2\t0.5", "100\t1000\t200\t500")
    with pytest.warns(ds.DataWarning, match="from the origin"):  # two markers: no spread to judge
        ds.read_csu(write_file(tmp_path, "r.txt", mm))


def test_csu_pos_y_without_pos_x_is_a_missing_column(tmp_path):
    text = CSU_TEXT.format(fy="500").replace("A.PosX", "A.Pos_X")
    with pytest.raises(ds.DataFormatError, match="missing column") as e:
        ds.read_csu(write_file(tmp_path, "r.txt", text))
    assert e.value.field == "A.PosX"


def test_truncated_c3d_is_refused(tmp_path):
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100]
    c["parameters"]["POINT"]["LABELS"]["value"] = ["A", "B", "C"]
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    pts = np.ones((4, 3, 50))
    pts[:3] = np.array([[1000.0, 1000, 100], [1200, 100, 100], [1100, 500, 200]]).T[:, :, None]
    c["data"]["points"] = pts
    full = tmp_path / "a.c3d"
    c.write(str(full))
    assert ds.read_c3d(full).positions.shape == (50, 3, 3)
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(full.read_bytes()[: int(full.stat().st_size * 0.8)])
    with pytest.raises(ds.DataFormatError, match="truncated"):
        ds.read_c3d(cut)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
    c.write(str(full))
    with pytest.raises(ds.DataFormatError, match="spread"):
        ds.read_c3d(full)


@needs_shared
@pytest.mark.parametrize("value, reason", [("NaN", "not finite"), ("1e308", "beyond"), ("-3", "negative"), ("heavy", "numbers")])
def test_osim_bad_mass_names_file_line_and_element(tmp_path, value, reason):
    text = (S01 / "subject01.osim").read_text()
    start = text.index("<mass>")
    bad = text[:start] + f"<mass>{value}</mass>" + text[text.index("</mass>", start) + len("</mass>") :]
    with pytest.raises(ds.DataFormatError, match=reason) as e:
        ds.read_osim(write_file(tmp_path, "m.osim", bad))
    assert e.value.line is not None and "Body[pelvis]" in e.value.field


@needs_shared
def test_osim_huge_mass_center_is_refused(tmp_path):
    text = (S01 / "subject01.osim").read_text()
    start = text.index("<mass_center>") + len("<mass_center>")
    bad = text[:start] + "1e308 0 0" + text[text.index("</mass_center>", start) :]
    with pytest.raises(ds.DataFormatError, match="beyond"):
        ds.read_osim(write_file(tmp_path, "m.osim", bad))


@pytest.mark.parametrize("osim", ["", "<OpenSimDocument><Model>", "not xml at all"])
def test_osim_empty_truncated_or_not_xml(tmp_path, osim):
    with pytest.raises(ds.DataFormatError) as e:
        ds.read_osim(write_file(tmp_path, "m.osim", osim))
    assert e.value.line is not None


@needs_shared
def test_degrees_read_as_radians_is_refused_before_the_analysis(tmp_path):
    text = (S01 / "subject01_walk_IK.mot").read_text().replace("inDegrees=yes", "inDegrees=no")
    osim = ds.read_osim(S01 / "subject01.osim")
    with pytest.raises(ds.DataFormatError, match="looks like degrees"):
        ds.read_coordinates(ds.read_storage(write_file(tmp_path, "ik.mot", text)), osim)


def test_embedded_trial_reads_with_warning_free_numbers():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        trial = ds.load_default()
    assert np.isfinite(trial.force).all()


@needs_shared
def test_shared_csu_trial_reads_with_its_missing_markers():
    trial = ds.read_csu(CSU)
    assert int(trial.header["missing_values"]) == 22


# registry ------------------------------------------------------------------------------------
def test_fetch_of_some_files_verifies_the_others_in_the_folder(tmp_path, monkeypatch):
    name = "csu-gait2d-subject7"
    folder = tmp_path / name
    folder.mkdir()
    (folder / "rawdata.txt").write_bytes(ds.embedded_path().joinpath("rawdata.txt").read_bytes())
    (folder / "LICENSE.txt").write_text("tampered")
    monkeypatch.setenv("JAXMBD_DATA_MIRROR", str(tmp_path))
    with pytest.raises(ds.ChecksumError, match="LICENSE.txt"):
        ds.fetch(name, files=["rawdata.txt"])
    monkeypatch.delenv("JAXMBD_DATA_MIRROR")
    assert ds.fetch(name, tmp_path, files=["rawdata.txt"]) == folder and not (folder / "LICENSE.txt").exists()


def test_load_default_checks_the_embedded_checksum(monkeypatch):
    import dataclasses

    from jaxmbd.datasets import registry

    entry = registry.REGISTRY["csu-gait2d-subject7"]
    bad = dataclasses.replace(entry, files=tuple(dataclasses.replace(f, sha256="0" * 64) for f in entry.files))
    monkeypatch.setattr(registry, "REGISTRY", {**registry.REGISTRY, "csu-gait2d-subject7": bad})
    with pytest.raises(ds.ChecksumError, match="rawdata.txt"):
        ds.load_default()
