"""The two real trials of the offline mirror ($JAXMBD_DATA_MIRROR or ../shared/datasets):
readers, conventions and gait events against the times the mirror's README states."""

import hashlib

import numpy as np
import pytest
from test_datasets_samples import real_data

from jaxmbd import datasets as ds

OSIM = "opensim-subject01"
CSU = "csu-gait2d-subject7"


@pytest.fixture(scope="module")
def grf():
    return ds.read_grf(real_data(OSIM, "subject01_walk_grf.mot"), real_data(OSIM, "subject01_walk_grf.xml"))


def test_grf_groups_and_bodies(grf):
    assert grf.n == 1501 and grf.header["nRows"] == "1501"
    assert set(grf.groups) == {"", "1"}
    assert grf.group("calcn_r") is grf.groups[""] and grf.group("calcn_l") is grf.groups["1"]
    np.testing.assert_allclose(grf.group("calcn_r").force[0], [101.5119767, 745.4661142, -47.44870554])
    np.testing.assert_allclose(grf.group("calcn_l").point[0], [0.81009656, -0.0075, -0.05354309])
    assert np.all(np.diff(grf.time) > 0)


def test_opensim_gait_events(grf):
    tol = 2e-3  # one sample at 600 Hz is 1.7 ms
    right = ds.gait_events(grf.time, grf.group("calcn_r").force[:, 1], threshold=20.0)
    left = ds.gait_events(grf.time, grf.group("calcn_l").force[:, 1], threshold=20.0)
    np.testing.assert_allclose(right.heel_strikes, [0.618, 1.853], atol=tol)
    # the right foot is in stance at t = 0; its first toe-off (0.165 s) precedes the stride
    np.testing.assert_allclose(right.toe_offs[right.toe_offs > 0.618], [1.410], atol=tol)
    np.testing.assert_allclose(left.heel_strikes, [1.247, 2.460], atol=tol)
    np.testing.assert_allclose(left.toe_offs, [0.788, 2.018], atol=tol)
    assert ds.strides(right.heel_strikes) == [pytest.approx((0.618, 1.853), abs=tol)]


def test_opensim_cop_masked_in_swing(grf):
    g = grf.group("calcn_l")
    cop = ds.mask_cop(g.point, g.force[:, 1])
    swing = (grf.time > 0.85) & (grf.time < 1.2)
    assert np.isnan(cop[swing]).all() and not np.isnan(cop[grf.time < 0.7]).any()


def test_ik_and_id_to_engine_convention():
    ik = ds.read_storage(real_data(OSIM, "subject01_walk_IK.mot"))
    assert ik.in_degrees is True and ik.n == 151 and ik.data.shape == (151, 10)
    assert ik.header["nColumns"] == "11"
    knee = ik.column("knee_angle_r")
    assert -70 < knee.min() < -60 and 0 < knee.max() < 6  # degrees, flexion negative
    eng = ds.opensim_coordinates_to_engine(ik, model="gait10dof18musc")
    k = eng.column("knee_angle_r")
    assert np.deg2rad(60) < k.max() < np.deg2rad(70) and k.min() > -np.deg2rad(6)  # flexion positive, rad
    np.testing.assert_array_equal(eng.column("pelvis_ty"), ik.column("pelvis_ty"))  # metres
    np.testing.assert_allclose(eng.column("hip_flexion_r"), np.deg2rad(ik.column("hip_flexion_r")))
    np.testing.assert_allclose(ds.engine_coordinates_to_opensim(eng).data, ik.data, atol=1e-12)

    gen = ds.read_storage(real_data(OSIM, "subject01_walk_ID.sto"))
    assert gen.in_degrees is False and gen.unit("knee_angle_r_moment") == "N m" and gen.unit("pelvis_tx_force") == "N"
    np.testing.assert_allclose(gen.time, ik.time, atol=1e-5)
    flipped = ds.opensim_generalized_forces_to_engine(gen)
    np.testing.assert_array_equal(flipped.column("knee_angle_r_moment"), -gen.column("knee_angle_r_moment"))


def test_filtering_the_ik_coordinates_at_6hz():
    ik = ds.read_storage(real_data(OSIM, "subject01_walk_IK.mot"))
    q = ds.opensim_coordinates_to_engine(ik).data
    smooth = ds.lowpass(q, 60.0, cutoff=6.0, order=4)
    assert smooth.shape == q.shape
    assert np.max(np.abs(smooth - q)) < np.deg2rad(5)
    rough = lambda x: np.abs(np.diff(x, 2, axis=0)).mean()  # noqa: E731
    assert rough(smooth) < rough(q)


def test_trc_markers_in_metres():
    m = ds.read_trc(real_data(OSIM, "subject01_walk.trc"))
    assert m.positions.shape == (151, 41, 3) and m.rate == 60.0 and m.header["Units"] == "mm"
    np.testing.assert_allclose(m.marker("R.ASIS")[0], [0.61724762, 1.05527502, 0.17078198])
    assert m.time[0] == 0 and m.time[-1] == pytest.approx(2.5, abs=0.02)
    heel = ds.sagittal(m)[:, m.names.index("R.Heel")]
    assert heel.shape == (151, 2) and 0 < np.nanmin(heel[:, 1]) < 0.2  # the heel is near the floor


def test_csu_trial_events_force_and_missing():
    t = ds.read_csu(real_data(CSU, "rawdata.txt"))
    assert t.n == 301 and t.time[0] == 7.0 and t.time[-1] == 10.0
    assert t.marker_names == ("RSHO", "RGTRO", "RLEK", "RLM", "RHEE", "RMT5")
    assert t.n_missing == 22
    assert t.missing_times.min() == pytest.approx(7.38) and t.missing_times.max() == pytest.approx(7.57)
    assert t.force[:, 1].max() == pytest.approx(702.2, abs=0.5)
    ev = ds.gait_events(t.time, t.force[:, 1], threshold=20.0)
    one_sample = 0.01 + 1e-9
    np.testing.assert_allclose(ev.heel_strikes, [7.21, 8.404, 9.592], atol=one_sample)
    np.testing.assert_allclose(ev.toe_offs, [7.986, 9.173], atol=2e-3)
    early = (t.time > 7.23) & (t.time < 7.58)  # heel to mid stance: CoP between heel and MT5
    heel, mt5 = t.marker("RHEE")[early, 0], t.marker("RMT5")[early, 0]
    assert np.all((t.cop[early] > heel) & (t.cop[early] < mt5))
    assert np.isnan(t.cop[t.force[:, 1] < 20]).all()
    pct, cycles = ds.normalise_strides(t.time, t.force, ev.heel_strikes, n_points=101)
    assert cycles.shape == (2, 101, 2) and np.all(cycles[:, 0, 1] < 60)


def test_embedded_copy_equals_the_mirror():
    shared = real_data(CSU, "rawdata.txt").read_bytes()
    shipped = ds.embedded_path().joinpath("rawdata.txt").read_bytes()
    assert shipped == shared
    assert hashlib.sha256(shipped).hexdigest() == ds.get(CSU).file("rawdata.txt").sha256
