"""The analyses' plausibility checks: ground reactions against body weight, and no output file
written with a non-finite value."""

import numpy as np
import pytest

from jaxmbd.biomech import checks

def test_ground_reaction_beyond_body_weights_is_refused():
    t = np.linspace(0, 1, 11)
    checks.check_ground_reactions("g.mot", t, np.full((11, 2), 700.0), 70.0, 9.81)
    with pytest.raises(checks.PlausibilityError, match=r"g\.mot.*body weights"):
        checks.check_ground_reactions("g.mot", t, np.full((11, 2), 7e5), 70.0, 9.81)


def test_non_finite_output_is_not_written(tmp_path):
    with pytest.raises(checks.PlausibilityError, match=r"out\.csv: not written: column 'b'"):
        checks.check_finite_output(tmp_path / "out.csv", ("a", "b"), np.array([[1.0, np.nan]]))
