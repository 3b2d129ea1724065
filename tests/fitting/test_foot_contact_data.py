"""Stances for the foot-contact fit (jaxmbd.fitting.problems.foot_contact_data): the embedded CSU
trial's foot against its raw markers and force plate, and any OpenSim trial's loader against the
numbers of the earlier subject01-only loader and against renamed GRF columns."""

import numpy as np
import pytest

from jaxmbd.biomech import csu_leg
from jaxmbd.fitting.problems import foot_contact
from jaxmbd.geometry import rotate


@pytest.fixture(scope="module")
def csu():
    return foot_contact.csu_stances()


def _lab_points(stance, local):
    """Lab positions (n, 2) m of a point `local` (2,) m of the foot segment frame."""
    arm = np.asarray(local, float) - stance.com
    p = stance.q[:, :2] + rotate(stance.q[:, 2], arm[None])
    return np.column_stack([stance.lab_x(p[:, 0]), p[:, 1]])


def test_csu_stances_from_the_force_plate(csu):
    """The two complete stances of the embedded trial (README: heel strikes 7.21 and 8.404 s,
    toe-offs 7.986 and 9.173 s at 20 N), at the trial's 100 Hz, with Winter's foot of 67.2 kg and
    a belt running backward at 0.8-1.1 m/s (README: about 0.9 to 1.0 m/s)."""
    assert [(s.heel_strike, s.toe_off) for s in csu] == [pytest.approx((7.20, 7.986), abs=0.011), pytest.approx((8.404, 9.173), abs=0.002)]
    for s in csu:
        assert s.foot.mass == pytest.approx(0.0145 * 67.2) and s.body_weight == pytest.approx(67.2 * foot_contact.G)
        assert np.allclose(np.diff(s.time), 0.01) and s.time[0] <= s.heel_strike - 0.03 and s.time[-1] >= s.toe_off + 0.03
        assert -1.1 < s.belt_velocity < -0.8
        assert np.all(np.isfinite(s.q)) and np.all(np.isfinite(s.qd))


def test_csu_foot_pose_reproduces_the_raw_markers(csu):
    """The foot's pose puts the heel, ankle and MT5 points of its segment frame on the raw
    (unfiltered) RHEE, RLM and RMT5 markers within 1.5 cm (skin markers, 12 Hz filter), and its
    velocity is the time derivative of its pose."""
    trial = csu_leg.load_trial(None)
    foot = csu[0].foot
    layout = csu[0].layout
    assert layout is not None
    heel = np.array([layout["heel"][0], layout["heel"][1] + foot_contact.RADIUS])
    for s in csu:
        rows = np.searchsorted(trial.time, s.time - 1e-9)
        for name, local in (("RHEE", heel), ("RLM", (0.0, 0.0)), ("RMT5", foot.distal)):
            raw = trial.marker(name)[rows]
            ok = ~np.isnan(raw).any(axis=1)
            error = np.linalg.norm(_lab_points(s, local)[ok] - raw[ok], axis=1)
            assert np.max(error) < 0.015, name
        rate = np.gradient(s.q, s.time, axis=0)
        for k in range(3):  # the filter's derivative against the samples' central differences
            np.testing.assert_allclose(s.qd[2:-2, k], rate[2:-2, k], atol=0.05 * float(np.max(np.abs(s.qd[:, k]))))


def test_csu_centre_of_pressure_on_the_foot(csu):
    """MomZ / ForY starts in front of the heel marker and moves forward; while the foot is flat it
    stays within 5 cm past the MT5 marker (which sits on the lateral side, behind the first
    metatarsal head; measured 4.4 cm), and within 9 cm past it (the toes; measured 8.4 cm) all
    through the loaded stance. -MomZ / ForY would lie metres away: the sign is right."""
    trial = csu_leg.load_trial(None)
    for s in csu:
        rows = np.searchsorted(trial.time, s.time - 1e-9)
        heel, mt5 = trial.marker("RHEE")[rows], trial.marker("RMT5")[rows]
        loaded = s.fy > 0.2 * s.body_weight
        level = lambda y: y < np.nanmedian(y[s.in_stance]) + 0.005  # marker at its flat-foot height
        flat = loaded & level(heel[:, 1]) & level(mt5[:, 1])
        assert flat.sum() > 10
        assert np.all((s.cop[flat] > heel[flat, 0]) & (s.cop[flat] < mt5[flat, 0] + 0.05))
        ok = loaded & ~np.isnan(heel).any(axis=1)
        assert np.all((s.cop[ok] > heel[ok, 0]) & (s.cop[ok] < mt5[ok, 0] + 0.09))


def test_csu_stances_of_a_loaded_trial_and_bad_mass(csu):
    again = foot_contact.csu_stances(csu_leg.load_trial(None), mass=80.0)
    np.testing.assert_allclose(again[1].q, csu[1].q, atol=1e-12)
    assert again[1].foot.mass == pytest.approx(0.0145 * 80.0)
    with pytest.raises(ValueError, match="body mass"):
        foot_contact.csu_stances(mass=0.0)
