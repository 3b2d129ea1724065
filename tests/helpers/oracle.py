"""OpenSim 4.6, the oracle of the OpenSim tests: imported once, or the test skips saying how to get it."""

import pytest

OPENSIM_ABSENT = "OpenSim 4.6 is the oracle here: pip install 'jaxmbd[opensim]'"


def opensim_or_skip():
    """The `opensim` module with its log file off and errors only, or a skip with `OPENSIM_ABSENT`."""
    osim = pytest.importorskip("opensim", reason=OPENSIM_ABSENT)
    osim.Logger.removeFileSink()  # no opensim.log in the working directory
    osim.Logger.setLevelString("error")
    return osim


def set_coordinates(model, state, names, values) -> None:
    """Put OpenSim `model`'s coordinates `names` at `values` (unlocked) in `state` and realize the positions."""
    for name, value in zip(names, values):
        coordinate = model.getCoordinateSet().get(name)
        coordinate.setLocked(state, False)
        coordinate.setValue(state, float(value), False)
    model.realizePosition(state)
