"""Stances for the foot-contact fit (jaxmbd.fitting.problems.foot_contact_data): the embedded CSU
trial's foot against its raw markers and force plate, and any OpenSim trial's loader against the
numbers of the earlier subject01-only loader and against renamed GRF columns."""

import numpy as np
import pytest

from jaxmbd.biomech import csu_leg
from jaxmbd.datasets import DataFormatError
from jaxmbd.fitting.problems import foot_contact
from jaxmbd.geometry import rotate

from helpers.paths import SUBJECT01, needs_shared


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


# The earlier subject01-only loader (the gait7 chain of subject01.osim written out by hand) gave,
# for the right and left stances: heel strike, toe-off (s), belt velocity (m/s), and at sample 40
# the foot's q [x m, y m, phi rad] and qd, fy N, fx N, cop m.
EARLIER = {
    "r": (0.6181779724279948, 1.4086472888836172, -1.0874325965596319,
          [0.9990782871789246, 0.07666516240446969, 0.021036900474709123], [-0.02466072643725581, -0.07189130794560405, -0.34019192438807655],
          740.400616222493, -98.18611235116909, 0.7360746095528581),
    "l": (1.2451939093090028, 2.017089844196774, -1.0935133505318415,
          [0.9962313732573462, 0.07350033451222636, -0.00463952225769422], [-0.007022289282318184, -0.08168124901938856, -0.29900950389537273],
          752.9384053777965, -101.82335927811138, 0.7147243272563527),
}  # fmt: skip
FILES = ("subject01_walk_IK.mot", "subject01_walk_grf.mot", "subject01.osim")


def _check_earlier(stances):
    for side, (hs, to, belt, q, qd, fy, fx, cop) in EARLIER.items():
        (s,) = stances[side]
        assert (s.heel_strike, s.toe_off) == pytest.approx((hs, to), abs=1e-12)
        assert s.belt_velocity == pytest.approx(belt, abs=1e-9) and s.body_weight == pytest.approx(72.6 * foot_contact.G, rel=1e-3)
        np.testing.assert_allclose(s.q[40], q, atol=1e-12)
        np.testing.assert_allclose(s.qd[40], qd, atol=1e-8)  # central differences of step 1e-5 s
        assert (s.fy[40], s.fx[40], s.cop[40]) == pytest.approx((fy, fx, cop), abs=1e-9)


def _renamed_grf(tmp_path, rename):
    """A copy of subject01's GRF file with its column labels renamed by `rename(label)`."""
    lines = (SUBJECT01 / FILES[1]).read_text().splitlines(keepends=True)
    k = next(i for i, line in enumerate(lines) if line.startswith("time"))
    lines[k] = "\t".join(rename(c) for c in lines[k].rstrip("\r\n").split("\t")) + "\n"
    path = tmp_path / "walk_grf.mot"
    path.write_text("".join(lines))
    return path


SIDE_NAMES = {
    "ground_force_r_vy": lambda c: c.replace("1_ground_", "ground_").replace("_force_", "_force_l_").replace("_torque_", "_torque_l_")
    if c.startswith("1_") else c.replace("_force_", "_force_r_").replace("_torque_", "_torque_r_"),
    "r_ground_force_vy": lambda c: c.replace("1_ground", "l_ground") if c.startswith("1_") else c if c == "time" else "r_" + c,
    "nearest body": lambda c: c.replace("1_ground", "left_foot_ground") if c.startswith("1_") else c if c == "time" else "plate2_" + c,
}


@needs_shared
def test_opensim_stances_are_the_earlier_loaders():
    """subject01 through the general loader (legs by topology, the model's own kinematics):
    the numbers of the earlier subject01-only loader, to rounding."""
    _check_earlier(foot_contact.load_trial(SUBJECT01))


@needs_shared
@pytest.mark.parametrize("layout", sorted(SIDE_NAMES))
def test_opensim_stances_find_the_feet_of_renamed_columns(tmp_path, layout):
    """The same stances from GRF columns named by side, or by nothing that says the side (the
    groups go to the foot nearest their centre of pressure)."""
    grf = _renamed_grf(tmp_path, SIDE_NAMES[layout])
    _check_earlier(foot_contact.opensim_stances(SUBJECT01 / FILES[0], grf, SUBJECT01 / FILES[2]))


@needs_shared
def test_opensim_stances_with_external_loads_swapped(tmp_path):
    """An ExternalLoads file decides: one that applies the '1_' group to calcn_r makes it the right foot."""
    xml = (SUBJECT01 / "subject01_walk_grf.xml").read_text()
    swapped = xml.replace("<applied_to_body>calcn_r<", "<applied_to_body>X<").replace("<applied_to_body>calcn_l<", "<applied_to_body>calcn_r<")
    loads = tmp_path / "loads.xml"
    loads.write_text(swapped.replace("<applied_to_body>X<", "<applied_to_body>calcn_l<"))
    found = foot_contact.opensim_stances(*(SUBJECT01 / f for f in FILES), external_loads=loads)
    assert found["r"][0].heel_strike == pytest.approx(EARLIER["l"][0], abs=1e-12)
    assert found["l"][0].heel_strike == pytest.approx(EARLIER["r"][0], abs=1e-12)


@needs_shared
def test_opensim_stances_of_an_unknown_column_layout(tmp_path):
    grf = _renamed_grf(tmp_path, lambda c: c.replace("ground_force_v", "Fv").replace("ground_force_p", "COP").replace("ground_torque_", "T"))
    with pytest.raises(DataFormatError, match=str(grf)):
        foot_contact.opensim_stances(SUBJECT01 / FILES[0], grf, SUBJECT01 / FILES[2])


def test_a_grf_file_without_centre_of_pressure_gives_nan_and_a_warning(csu):
    """A GRF file whose point columns are zero (a simulation's output, e.g. Moco's) has no CoP to
    compare with: the CoP RMS is NaN and named in a warning, never a number against zeros."""
    import dataclasses
    import math

    train, other = csu[1], csu[0]
    blank = dataclasses.replace(other, cop=np.zeros_like(other.cop))
    assert not foot_contact.without_cop(train) and foot_contact.without_cop(blank)
    model, _ = foot_contact.foot_model(train)
    _, report = foot_contact.evaluate(model, train, blank)
    assert math.isfinite(report["train"]["cop_rms_m"]) and math.isnan(report["heldout"]["cop_rms_m"])
    assert math.isfinite(report["heldout"]["vertical"]["r"])
    (warning,) = foot_contact.cop_warnings(train, blank)
    assert "no centre of pressure" in warning and "cop_rms_m is NaN" in warning
