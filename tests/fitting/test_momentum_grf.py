"""The momentum-balance prediction of each foot's ground reaction (`problems.momentum_grf`) on
OpenSim's subject01 walk: trained (its one heel-strike delay) on the right stance, judged on the
left foot's, whose force data it never sees."""

import pytest
from helpers.paths import SUBJECT01

from jaxmbd.fitting.problems import foot_contact, momentum_grf


@pytest.fixture(scope="module")
def stances():
    if not SUBJECT01.is_dir():
        pytest.skip("the shared subject01 walk is absent")
    return foot_contact.load_trial(SUBJECT01)


def test_held_out_foot_of_subject01(stances):
    """Held-out vertical r 0.997 / 3.0 % BW, AP r 0.913 / 4.0 % BW, CoP 2.0 cm (train 3.6 cm),
    delay 26 ms when written (the contact fit: 0.915 / 17.7, 0.77 / 7.7, 7.7 cm); the issue's
    anchors are r >= 0.97, <= 8 % BW, r >= 0.85, <= 5 % BW and 3 cm."""
    fit = momentum_grf.fit_momentum(SUBJECT01 / "subject01_walk_IK.mot", SUBJECT01 / "subject01.osim", stances["r"][0], stances["l"][0])
    assert 0.01 < fit.strike_delay < 0.045
    held = fit.report["heldout"]
    assert held["vertical"]["r"] > 0.99 and held["vertical"]["rms_bw_pct"] < 4.0
    assert held["ap"]["r"] > 0.88 and held["ap"]["rms_bw_pct"] < 4.5
    assert held["cop_rms_m"] < 0.03 and fit.report["train"]["cop_rms_m"] < 0.045
    entry = momentum_grf.report_entry(fit)
    assert entry["heldout_grf_vertical_r"] == held["vertical"]["r"] and entry["strike_delay_s"] == fit.strike_delay
