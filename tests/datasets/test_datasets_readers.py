"""Readers on small files written by the tests: values, units, metadata, record behaviour."""

import contextlib
import dataclasses

import numpy as np
import pytest
from test_datasets_samples import CSU, GRF, GRF_LR, STO, STO_OLD, TRC, XML, write

from jaxmbd import datasets as ds


def test_storage_version1_raw_values_and_header(tmp_path):
    st = ds.read_storage(write(tmp_path, STO, ".sto"))
    assert isinstance(st, ds.Storage)
    np.testing.assert_allclose(st.time, [0, 0.01, 0.02])
    assert st.columns == ("pelvis_tx", "knee_angle_r", "hip_flexion_r", "knee_angle_l")
    assert st.data.shape == (3, 4)
    np.testing.assert_allclose(st.column("knee_angle_r"), [-10, -20, -30])  # raw degrees, raw sign
    assert st.in_degrees is True
    assert st.units == ("m", "deg", "deg", "deg")
    assert st.unit("pelvis_tx") == "m"
    assert st.header["version"] == "1" and st.header["nRows"] == "3"
    assert st.title == "Coordinates"
    assert "Units are S.I. units (second, meters, Newtons, ...)" in st.comments
    assert st.source.endswith("sample.sto")
    with pytest.raises(KeyError, match="no column"):
        st.column("nope")


def test_storage_older_style_header(tmp_path):
    st = ds.read_storage(write(tmp_path, STO_OLD, ".mot"))
    assert st.title == "walk_ik"
    assert st.header["datarows"] == "2" and st.header["range"] == "0.0 0.01"
    assert st.in_degrees is None and st.units == ("", "")
    np.testing.assert_allclose(st.data, [[1, 2], [3, 4]])


def test_storage_without_counts_and_crlf(tmp_path):
    text = "title\r\ninDegrees=no\r\nendheader\r\ntime a_moment\r\n0 1\r\n1 2\r\n"
    st = ds.read_storage(write(tmp_path, text, ".sto"))
    assert st.in_degrees is False and st.units == ("N m",)
    np.testing.assert_allclose(st.column("a_moment"), [1, 2])


def test_records_are_frozen(tmp_path):
    st = ds.read_storage(write(tmp_path, STO, ".sto"))
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.time = None
    with pytest.raises(ValueError):
        st.data[0, 0] = 1.0
    with pytest.raises(TypeError):
        st.header["version"] = "2"


@pytest.mark.parametrize("unit,scale", [("mm", 1e-3), ("cm", 1e-2), ("m", 1.0)])
def test_trc_units_missing_markers_and_rate(tmp_path, unit, scale):
    # numbers of hundreds of millimetres declared in metres are read as declared, with a warning
    doubtful = pytest.warns(ds.DataWarning, match="look like another unit") if unit == "m" else contextlib.nullcontext()
    with doubtful:
        m = ds.read_trc(write(tmp_path, TRC.replace("\tmm\t", f"\t{unit}\t"), ".trc"))
    assert isinstance(m, ds.MarkerTrajectory)
    assert m.names == ("Heel", "Toe") and m.rate == 100.0
    assert m.positions.shape == (3, 2, 3)
    np.testing.assert_allclose(m.marker("Heel")[0], np.array([100, 200, 300]) * scale)
    assert np.isnan(m.marker("Toe")[1]).all() and not np.isnan(m.marker("Toe")[[0, 2]]).any()
    assert m.missing.tolist() == [[False, False], [False, True], [False, False]]
    assert m.header["Units"] == unit
    assert m.columns[:3] == ("Heel_x", "Heel_y", "Heel_z") and m.units == ("m",) * 6
    np.testing.assert_allclose(m.column("Toe_z"), np.array([600, np.nan, 620]) * scale, equal_nan=True)


def test_grf_groups_with_and_without_external_loads(tmp_path):
    path = write(tmp_path, GRF, ".mot")
    g = ds.read_grf(path)
    assert set(g.groups) == {"", "1"}
    right = g.group("")
    assert right.force.shape == right.point.shape == right.torque.shape == (4, 3)
    np.testing.assert_allclose(right.force[:, 1], [700, 701, 702, 703])
    np.testing.assert_allclose(right.point[0], [0.3, 0, 0.1])
    np.testing.assert_allclose(g.group("1").torque[:, 2], [0, -1, -2, -3])
    assert right.body is None and right.force_identifier == "ground_force_v"
    assert g.unit("ground_force_vx") == "N" and g.unit("1_ground_force_px") == "m" and g.unit("ground_torque_y") == "N m"

    loads = ds.read_external_loads(write(tmp_path, XML, ".xml"))
    assert set(loads) == {"calcn_r", "calcn_l"}
    assert loads["calcn_l"].force_identifier == "1_ground_force_v"
    assert loads["calcn_r"].torque_identifier == "ground_torque_" and loads["calcn_r"].datafile == "walk_grf.mot"
    for xml in (tmp_path / "sample.xml", loads):
        g2 = ds.read_grf(path, xml)
        assert g2.group("calcn_r").key == "" and g2.group("calcn_l").key == "1"
        np.testing.assert_array_equal(g2.group("calcn_l").force, g.group("1").force)


def test_grf_letter_prefixes_and_missing_torque(tmp_path):
    g = ds.read_grf(write(tmp_path, GRF_LR, ".mot"))
    assert set(g.groups) == {"l", "r"}
    np.testing.assert_allclose(g.group("r").force[0], [7, 8, 9])
    np.testing.assert_allclose(g.group("l").point[0], [4, 5, 6])
    assert not g.group("l").torque.any()


def test_csu_markers_force_cop_and_missing(tmp_path):
    t = ds.read_csu(write(tmp_path, CSU))
    assert isinstance(t, ds.PlanarGaitTrial)
    assert t.marker_names == ("RHEE", "RMT5") and t.plate == "FP2"
    assert t.markers.shape == (3, 2, 2) and t.force.shape == (3, 2) and t.moment.shape == (3,)
    assert t.n_missing == 2 and t.missing_times.tolist() == [7.01]
    assert t.header["missing_values"] == "2"
    np.testing.assert_allclose(t.cop, [np.nan, 0.70, 0.75], equal_nan=True)  # |Fy| = 1 N < 20 N masked
    t2 = ds.read_csu(write(tmp_path, CSU), cop_threshold=0.5)
    assert t2.cop[0] == pytest.approx(0.5)
    assert t.units[:2] == ("m", "m") and t.unit("FP2.ForY") == "N" and t.unit("FP2.MomZ") == "N m"
    assert t.rate == pytest.approx(100.0)


def test_coordinates_to_engine_and_back(tmp_path):
    st = ds.read_storage(write(tmp_path, STO, ".sto"))
    eng = ds.opensim_coordinates_to_engine(st, model="gait10dof18musc")
    assert eng.in_degrees is False and eng.units == ("m", "rad", "rad", "rad")
    np.testing.assert_allclose(eng.column("pelvis_tx"), st.column("pelvis_tx"))  # metres untouched
    np.testing.assert_allclose(eng.column("knee_angle_r"), np.deg2rad([10, 20, 30]))  # flexion positive
    np.testing.assert_allclose(eng.column("hip_flexion_r"), np.deg2rad([20, 21, 22]))
    assert eng.header["inDegrees"] == "no" and eng.header["convention"] == "engine"
    back = ds.engine_coordinates_to_opensim(eng, model="gait10dof18musc")
    np.testing.assert_allclose(back.data, st.data, atol=1e-12)
    assert back.in_degrees is True and back.units == st.units
    # a model whose knee flexion is already positive keeps the sign
    pos = ds.opensim_coordinates_to_engine(st, model="rajagopal2015")
    np.testing.assert_allclose(pos.column("knee_angle_r"), np.deg2rad([-10, -20, -30]))
    rad = ds.engine_coordinates_to_opensim(eng, in_degrees=False)
    np.testing.assert_allclose(rad.column("knee_angle_r"), np.deg2rad([-10, -20, -30]))


def test_conversion_needs_to_know_the_units(tmp_path):
    st = ds.read_storage(write(tmp_path, STO_OLD, ".mot"))
    with pytest.raises(ValueError, match="inDegrees"):
        ds.opensim_coordinates_to_engine(st)
    eng = ds.opensim_coordinates_to_engine(st, in_degrees=False)
    np.testing.assert_allclose(eng.column("knee_angle_l"), [-1, -3])
    with pytest.raises(ValueError, match="unknown model"):
        ds.opensim_coordinates_to_engine(st, model="nope", in_degrees=True)


def test_sign_table_is_explicit():
    assert ds.OPENSIM_KNEE_FLEXION_SIGN["gait10dof18musc"] == -1
    assert ds.OPENSIM_KNEE_FLEXION_SIGN["gait2354"] == -1
    assert ds.OPENSIM_KNEE_FLEXION_SIGN["rajagopal2015"] == +1
    assert ds.knee_flexion_sign("Gait10dof18musc") == -1
    assert "radians" in ds.ENGINE_CONVENTION


def test_generalized_forces_knee_moment_sign(tmp_path):
    text = "ID\nversion=1\nnRows=2\nnColumns=3\ninDegrees=no\nendheader\ntime\tknee_angle_r_moment\thip_flexion_r_moment\n0\t5\t7\n1\t-2\t8\n"
    st = ds.read_storage(write(tmp_path, text, ".sto"))
    eng = ds.opensim_generalized_forces_to_engine(st)
    np.testing.assert_allclose(eng.column("knee_angle_r_moment"), [-5, 2])
    np.testing.assert_allclose(eng.column("hip_flexion_r_moment"), [7, 8])
    np.testing.assert_allclose(ds.engine_generalized_forces_to_opensim(eng).data, st.data)


def test_sagittal_projection(tmp_path):
    m = ds.read_trc(write(tmp_path, TRC, ".trc"))
    xy = ds.sagittal(m)
    assert xy.shape == (3, 2, 2)
    np.testing.assert_allclose(xy[0, 0], [0.1, 0.2])
    np.testing.assert_allclose(ds.sagittal(m, forward="-z", up="x")[0, 0], [-0.3, 0.1])
    with pytest.raises(ValueError):
        ds.sagittal(m, forward="x", up="x")
