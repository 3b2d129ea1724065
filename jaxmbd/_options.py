"""Option groups of `simulate`: the run's trust checks and the contact-memory parameters."""

import equinox as eqx

from ._checks import check_positive

# Default trust check: largest energy balance error over the run's energy scale (`energy_scale`).
ENERGY_TOLERANCE = 1e-6
# Contact memory (docs/contact.md): relaxation time (s) towards the penetration rate while a
# contact is open, and penetration depth (m) over which it is frozen at impact.
MEMORY_RELAXATION = 0.01
MEMORY_RAMP = 1e-5


class Checks(eqx.Module):
    """When a run fails or warns.

    - `max_violation`: the run fails (status `constraint_violation`) when max |Phi| (m or rad)
      exceeds this: the stabilisation lost the constraints, typically at a locking posture that
      a driver forces the mechanism through, or with too large a step. Adaptive solvers are
      checked at the saved times. Default 1e-3.
    - `energy_tolerance`: where the energy balance error |E - E(t0) - W| exceeds this times the
      run's energy scale (largest kinetic energy + ranges of the gravity and elastic energies,
      J), the run gets the warning status `energy_drift` with the first such time: it finished,
      but its step or tolerances are too coarse for its fastest motion. Default 1e-6; None
      switches the check off.
    """

    max_violation: float = 1e-3
    energy_tolerance: float | None = ENERGY_TOLERANCE

    def __check_init__(self):
        check_positive("Checks", max_violation=self.max_violation)
        if self.energy_tolerance is not None:
            check_positive("Checks", energy_tolerance=self.energy_tolerance)


class ContactMemory(eqx.Module):
    """The approach-velocity memory of Lankarani-Nikravesh and Flores contacts (docs/contact.md):
    `relaxation` (s), its relaxation time towards the penetration rate while the contact is
    open (default 0.01; with diffrax solvers also that of a bristle's deflection towards 0 while
    open), and `ramp` (m), the depth over which it freezes at impact (default 1e-5)."""

    relaxation: float = MEMORY_RELAXATION
    ramp: float = MEMORY_RAMP

    def __check_init__(self):
        check_positive("ContactMemory", relaxation=self.relaxation, ramp=self.ramp)
