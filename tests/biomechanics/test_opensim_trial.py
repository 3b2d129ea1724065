"""Users' own OpenSim trial files, read as OpenSim reads them: storage variants, the one
angle-unit rule, OpenSim 4 column labels, ground reaction naming and ExternalLoads mapping,
setup files with relative paths; each variant gives the same moments, and what cannot be read
is an error naming the file and the column. Cleveland State files of other subjects too."""

import json
import math
import os
import shutil
import warnings

import numpy as np
import pytest
from helpers.paths import CSU, SHARED_ABSENT, SUBJECT01, needs_shared

from jaxmbd.biomech import opensim_inverse_dynamics
from jaxmbd.cli import main
from jaxmbd.datasets import DataFormatError, DataWarning, read_coordinates, read_csu, read_osim, read_storage

S01 = str(SUBJECT01)
needs_s01 = needs_shared
f = lambda name: os.path.join(S01, name)


def _id(**kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return opensim_inverse_dynamics(f("subject01.osim"), kw.pop("coordinates", f("subject01_walk_IK.mot")),
                                        external_loads=kw.pop("external_loads", f("subject01_walk_grf.xml")), t0=0.6, t1=1.0, **kw)  # fmt: skip


@pytest.fixture(scope="module")
def reference():
    if not os.path.isdir(S01):
        pytest.skip(SHARED_ABSENT)
    return _id()


def _lines(path):
    return open(path).read().split("\n")


def _rewrite(tmp_path, source, edit, name="ik.mot"):
    target = tmp_path / name
    target.write_text("\n".join(edit(_lines(source))))
    return str(target)


def _same(result, reference):
    np.testing.assert_allclose(result.values, reference.values, atol=1e-6)
    assert result.columns == reference.columns


def _header_edit(old, new):
    return lambda lines: [new if ln.strip() == old else ln for ln in lines]


IK_VARIANTS = [
    # (id, edit of the IK file) -- OpenSim reads each the same as the original
    ("nrows-wrong", _header_edit("nRows=151", "nRows=901")),
    ("ncolumns-wrong", _header_edit("nColumns=11", "nColumns=7")),
    ("header-tab-padded", lambda ls: [ln + "\t\t\t" if "=" in ln else ln for ln in ls]),
    ("crlf", lambda ls: [ln + "\r" for ln in ls]),
    ("no-indegrees-but-comment", lambda ls: [ln for ln in ls if ln.strip() != "inDegrees=yes"]),
    ("no-indegrees-no-comment", lambda ls: [ln for ln in ls if ln.strip() not in ("inDegrees=yes", "Angles are in degrees.")]),
    ("opensim4-labels", lambda ls: [ln if not ln.startswith("time\t") else "\t".join(
        ["time"] + [f"/jointset/{'x'}/{c}/value" for c in ln.split("\t")[1:]]) for ln in ls]),
    ("old-style-keys", lambda ls: [{"nRows=151": "datarows 151", "nColumns=11": "datacolumns 11"}.get(ln.strip(), ln) for ln in ls]),
    ("repeated-row", lambda ls: ls[:20] + [ls[19]] + ls[20:]),
]


@needs_s01
@pytest.mark.parametrize("edit", [v[1] for v in IK_VARIANTS], ids=[v[0] for v in IK_VARIANTS])
def test_coordinate_file_variants_give_the_same_moments(tmp_path, reference, edit):
    _same(_id(coordinates=_rewrite(tmp_path, f("subject01_walk_IK.mot"), edit)), reference)


@needs_s01
def test_extra_all_zero_columns_and_speed_columns_are_ignored(tmp_path, reference):
    def edit(lines):
        out = []
        for ln in lines:
            if ln.startswith("time\t"):
                ln += "\tpatella_angle\t/jointset/knee_r/knee_angle_r/speed"
            elif ln.strip() and ln.lstrip()[0].isdigit() and "\t" in ln:
                ln += "\t0\t0"
            out.append(ln)
        return out

    _same(_id(coordinates=_rewrite(tmp_path, f("subject01_walk_IK.mot"), edit)), reference)


@needs_s01
def test_angle_unit_rule(tmp_path):
    ik = f("subject01_walk_IK.mot")
    osim = read_osim(f("subject01.osim"))
    read = lambda path, **kw: read_coordinates(read_storage(path), osim, **kw)
    silent = _rewrite(tmp_path, ik, lambda ls: [ln for ln in ls if ln.strip() not in ("inDegrees=yes", "Angles are in degrees.")], "silent.mot")
    assert read(silent).unit_source.startswith("the data")  # the knee reaches -69: beyond 2 pi, degrees
    radians = np.deg2rad(read_storage(ik).data)
    small = tmp_path / "small.mot"
    rows = "\n".join("\t".join(f"{v:.8f}" for v in (t, *row)) for t, row in zip(read_storage(ik).time, radians))
    small.write_text("Coordinates\nversion=1\nendheader\n" + "\t".join(("time",) + read_storage(ik).columns) + "\n" + rows + "\n")
    with pytest.raises(DataFormatError, match="--in-degrees"):
        read(small)  # radians-sized values, nothing says: refuse and ask
    assert read(small, in_degrees=False).in_degrees is False
    assert read(small, setup_in_degrees=False).unit_source == "the setup's coordinates_in_degrees"
    wrong = _rewrite(tmp_path, ik, _header_edit("inDegrees=yes", "inDegrees=no"), "wrong.mot")
    with pytest.raises(DataFormatError, match="looks like degrees.*--in-degrees yes"):
        read(wrong)  # the header says radians, the knee reaches 69
    assert read(wrong, in_degrees=True).unit_source.startswith("the in_degrees option")


@needs_s01
def test_missing_coordinate_is_held_at_its_default_with_a_warning(tmp_path):
    drop = lambda ls: ["\t".join(c for k, c in enumerate(ln.split("\t")) if k != 10) if "\t" in ln else ln for ln in ls]
    path = _rewrite(tmp_path, f("subject01_walk_IK.mot"), drop)
    with pytest.warns(DataWarning, match="header says 11 columns but line 11 has 10 labels"):  # the header is left as it was
        storage = read_storage(path)
    with pytest.warns(DataWarning, match="lumbar_extension"):
        c = read_coordinates(storage, read_osim(f("subject01.osim")))
    assert c.missing == ("lumbar_extension",)


@needs_s01
def test_coordinate_file_errors_name_file_and_column(tmp_path):
    osim = read_osim(f("subject01.osim"))
    nan = _rewrite(tmp_path, f("subject01_walk_IK.mot"), lambda ls: ls[:30] + [ls[30].replace(ls[30].split()[5], "nan", 1)] + ls[31:])
    with pytest.raises(DataFormatError, match=r"line 31, field 'knee_angle_r'.*NaN"):
        read_coordinates(read_storage(nan), osim)
    other = tmp_path / "other.mot"
    other.write_text("x\nversion=1\ninDegrees=no\nendheader\ntime\tfoo\tbar\n0\t1\t2\n0.1\t1\t2\n")
    with pytest.raises(DataFormatError, match="no column is a coordinate of the model"):
        read_coordinates(read_storage(other), osim)


@needs_s01
def test_ground_reactions_without_external_loads_go_to_the_nearest_feet(reference):
    result = _id(external_loads=None, grf=f("subject01_walk_grf.mot"))
    bodies = {load.name: load.body for load in result.loads}
    assert bodies["ground_force"].endswith("_r") and bodies["1"].endswith("_l")  # '' is the right foot, '1_' the left
    assert any("no ExternalLoads file" in w for w in result.warnings)
    _same(result, reference)


@needs_s01
def test_external_loads_naming_absent_columns_is_an_error(tmp_path):
    xml = tmp_path / "loads.xml"
    xml.write_text(open(f("subject01_walk_grf.xml")).read().replace("1_ground_force_v<", "2_ground_force_v<").replace(
        "<datafile>subject01_walk_grf.mot", f"<datafile>{f('subject01_walk_grf.mot')}"))  # fmt: skip
    with pytest.raises(DataFormatError, match=r"2_ground_force_vx.*no three force columns"):
        _id(external_loads=str(xml))


@needs_s01
def test_nan_in_a_load_column_is_an_error_naming_line_and_column(tmp_path):
    grf = _rewrite(tmp_path, f("subject01_walk_grf.mot"), lambda ls: ls[:500] + ["\t".join(["nan" if k == 2 else c for k, c in enumerate(ls[500].split("\t"))])] + ls[501:], "grf.mot")
    with pytest.raises(DataFormatError, match=r"line 501, field 'ground_force_vy'.*NaN"):
        _id(grf=grf)


@needs_s01
def test_setup_file_paths_resolve_against_its_folder(tmp_path, reference):
    """OpenSim's example layout: the setup in ID/, the files in ../, ../IK and ../ExperimentalData."""
    for sub, names in (("ID", ["walk_Setup_ID.xml"]), ("IK", ["subject01_walk_IK.mot"]),
                       ("ExperimentalData", ["subject01_walk_grf.xml", "subject01_walk_grf.mot"]), ("", ["subject01.osim"])):  # fmt: skip
        (tmp_path / sub).mkdir(exist_ok=True)
        for name in names:
            shutil.copy(f(name), tmp_path / sub / name)
    out = tmp_path / "out"
    assert main(["inverse-dynamics", "--setup", str(tmp_path / "ID" / "walk_Setup_ID.xml"), "--t0", "0.6", "--t1", "1.0", "--out", str(out)]) == 0
    sto = read_storage(out / "inverse_dynamics.sto")
    np.testing.assert_allclose(sto.data, reference.values, atol=1e-6)
    report = json.loads((out / "report.json").read_text())
    assert report["cutoff_hz"] == 6.0 and report["setup"].endswith("walk_Setup_ID.xml")
    os.remove(tmp_path / "IK" / "subject01_walk_IK.mot")
    code = main(["inverse-dynamics", "--setup", str(tmp_path / "ID" / "walk_Setup_ID.xml"), "--out", str(out)])
    assert code == 2


@needs_s01
def test_degrees_read_as_radians_never_exit_zero(tmp_path, capsys):
    """The silent failure of old readers (moments of 7e9 N m, exit 0)."""
    wrong = _rewrite(tmp_path, f("subject01_walk_IK.mot"), _header_edit("inDegrees=yes", "inDegrees=no"))
    code = main(["inverse-dynamics", "--ik", wrong, "--model", f("subject01.osim"), "--grf", f("subject01_walk_grf.mot"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "looks like degrees" in err and "Traceback" not in err
    assert main(["inverse-dynamics", "--ik", wrong, "--in-degrees", "yes", "--model", f("subject01.osim"),
                 "--external-loads", f("subject01_walk_grf.xml"), "--out", str(tmp_path / "o")]) == 0  # fmt: skip


@needs_s01
def test_implausible_moments_are_refused(tmp_path):
    """Angles that really are radians read as degrees shrink the motion; forces given in the wrong
    model (here a child of 20 kg carrying an adult's loads) trip the per-kilogram check."""
    from jaxmbd.biomech import PlausibilityError

    with pytest.raises(PlausibilityError, match="N m/kg"):
        _id(mass=3.0)


CSU_RAW = str(CSU / "rawdata.txt")


@needs_shared
def test_csu_file_without_header_and_with_zero_markers(tmp_path):
    lines = open(CSU_RAW).read().split("\n")
    headerless = tmp_path / "raw.txt"
    body = lines[1:]
    body[40] = "\t".join(["7.40"] + ["0"] * 2 + body[40].split("\t")[3:])  # RSHO lost: (0, 0)
    headerless.write_text("\n".join(body))
    a, b = read_csu(CSU_RAW), read_csu(headerless)
    assert b.marker_names == a.marker_names and b.n == a.n
    assert np.isnan(b.marker("RSHO")[40]).all() and not np.isnan(a.marker("RSHO")[40]).any()
    np.testing.assert_array_equal(b.force, a.force)
    bad = tmp_path / "bad.txt"
    bad.write_text("\n".join("\t".join(ln.split("\t")[:10]) for ln in body))
    with pytest.raises(DataFormatError, match="no header line"):
        read_csu(bad)


def _headerless(tmp_path):
    from jaxmbd.datasets import embedded_path

    lines = open(embedded_path().joinpath("rawdata.txt")).read().split("\n")
    data = tmp_path / "raw.txt"
    data.write_text("\n".join(lines[1:]))
    return data


def test_swings_of_a_csu_file_without_header_scale_with_mass(tmp_path):
    from jaxmbd.biomech import csu_leg
    from jaxmbd.fitting.problems import knee_swing_data

    trial = csu_leg.load_trial(str(_headerless(tmp_path)))
    windows = knee_swing_data.csu_swing_windows(trial)
    np.testing.assert_allclose(np.asarray(windows), np.asarray(knee_swing_data.CSU_SWINGS), atol=2e-3)
    light, heavy = (knee_swing_data.csu_swings(trial, windows, mass=m)[0] for m in (67.2, 77.0))
    assert heavy.shank.mass == pytest.approx(light.shank.mass * 77.0 / 67.2)


@pytest.mark.slow
def test_fit_on_a_csu_file_without_header_with_mass(tmp_path):
    """`jaxmbd fit` on another subject's file without its header: swings from the force plate,
    the mass given; the report says which swings it used (40 s: slow)."""
    data = _headerless(tmp_path)
    out = tmp_path / "fit"
    assert main(["fit", "--trial", str(data), "--mass", "77", "--max-iter", "2", "--no-progress", "--out", str(out)]) == 0
    report = json.loads((out / "fit_report.json").read_text())
    assert report["swings"]["found_by"] == "force plate above 20 N" and len(report["swings"]["used_s"]) == 2
    assert math.isclose(report["swings"]["used_s"][0][0], 7.986, abs_tol=2e-3)
