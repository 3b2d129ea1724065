"""Exceptions raised by jaxmbd."""


class ModelError(ValueError):
    """A model is malformed: unknown or duplicate names, bad shapes or values, wrong structure.

    The message names the offending entry (body, joint, driver, force, file line or parameter
    path) and what was expected; `print(model)` shows the bodies, constraints and dof."""


class ConfigurationError(ValueError):
    """A configuration is malformed: a sweep or fit config file that is not valid TOML or lacks a
    required table, an unknown option value (a parameter transform, a sampler), a bad command-line
    option. The message names the file or option and what was expected. Model values and
    structure raise `ModelError`; data files `jaxmbd.datasets.DataFormatError`."""


class SimulationError(RuntimeError):
    """An analysis failed during a run (singular Jacobian, Newton not converging, non-finite state).

    The message gives the time and constraint of the first failure and what to try next; pass
    `throw=False` to get the `Solution` anyway and read its `status`, `t_fail` and `fail_row`."""


class SimulationWarning(UserWarning):
    """A run finished but its result cannot be trusted to the stated tolerance (for example the
    energy balance drifted: the step is too large for the fastest motion). The `Solution`
    carries a warning status (`RESULTS.energy_drift`) with the time it was first seen."""
