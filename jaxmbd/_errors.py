"""Exceptions raised by jaxmbd."""


class ModelError(ValueError):
    """A model is malformed: unknown or duplicate names, bad shapes or values, wrong structure."""


class SimulationError(RuntimeError):
    """An analysis failed during a run (singular Jacobian, Newton not converging, non-finite state)."""
