"""The model: bodies, constraints, drivers, force elements and gravity as one pytree."""

import equinox as eqx
import jax
import jax.core
import jax.numpy as jnp
import numpy as np

from ._constraints import AbstractConstraint, AbstractDriver
from ._custom_types import Array, Float
from ._errors import ModelError
from ._forces import AbstractForce
from ._functions import prepare_functions


class Model(eqx.Module):
    """A planar multibody system in Cartesian body coordinates q_i = [x_i, y_i, phi_i].

    **Static/dynamic rule.** Every `jax.Array` field anywhere in the tree is a differentiable
    leaf: masses, inertias, initial states, body-fixed points, lengths, axes, angles, spring and
    damper constants, driver-function parameters, gravity and the Baumgarte parameters. Everything
    that fixes the *structure* (body names and indices, constraint families and their counts,
    force-element types, which function kind a driver uses) is static metadata
    (`eqx.field(static=True)` or the Python types of the tree), so `jax.jit`, `jax.grad` and
    `jax.vmap` act on a `Model` directly and recompile only when the structure changes.

    **Attributes:**
    - `body_names`: (nbody,) names, in file order; "ground" is the fixed body 0 and not listed.
    - `mass`: (nbody,) kg. `inertia`: (nbody,) kg m^2, polar moment about the centre of mass.
    - `q0`, `qd0`: (nbody, 3) initial state [x m, y m, phi rad] and its rate (or a guess that
      `assemble` corrects).
    - `gravity`: (2,) m/s^2. `alpha`, `beta`: Baumgarte parameters (1/s).
    - `joints`, `drivers`: tuples of constraint families, each a batch of one type.
    - `forces`: tuple of force elements.

    Build models with `ModelBuilder`, `jaxmbd.load_model` or the zoo in `jaxmbd.models`.
    Functions never mutate a model; use `eqx.tree_at` or `Model.replace` for variants.
    """

    body_names: tuple[str, ...] = eqx.field(static=True)
    mass: jax.Array
    inertia: jax.Array
    q0: jax.Array
    qd0: jax.Array
    gravity: jax.Array
    joints: tuple[AbstractConstraint, ...]
    drivers: tuple[AbstractDriver, ...]
    forces: tuple[AbstractForce, ...]
    alpha: jax.Array
    beta: jax.Array

    @property
    def nbody(self) -> int:
        return len(self.body_names)

    @property
    def driver_names(self) -> tuple[str, ...]:
        """Names of the drivers in row order (the columns of `Solution.driver_reactions`)."""
        return tuple(name for g in self.drivers for name in g.names)

    @property
    def constraint_families(self) -> tuple[AbstractConstraint, ...]:
        """Joints then drivers: the order of the rows of Phi and of lambda."""
        return tuple(self.joints) + tuple(self.drivers)

    @property
    def nconstraints(self) -> int:
        return sum(len(g) * g.nequations for g in self.constraint_families)

    @property
    def njoint_equations(self) -> int:
        return sum(len(g) * g.nequations for g in self.joints)

    @property
    def ndof(self) -> int:
        """Degrees of freedom counted from equations: 3 nbody - nconstraints (rank not checked)."""
        return 3 * self.nbody - self.nconstraints

    def body_index(self, name: str) -> int:
        """Index of a body in the augmented numbering (ground = 0, bodies from 1)."""
        if name == "ground":
            return 0
        try:
            return self.body_names.index(name) + 1
        except ValueError:
            raise ModelError(f"unknown body {name!r}; bodies are {list(self.body_names)} and 'ground'") from None

    def prepared(self) -> "Model":
        """The model with its derived data computed: each `Spline`'s coefficients from its samples.
        Analyses prepare the model they are given themselves; prepare it once yourself before
        evaluating `constraint_system`, `jacobian_singular_values` or driver functions at many
        times (an unprepared spline solves for its coefficients at every evaluation)."""
        return prepare_functions(self)

    def replace(self, **changes) -> "Model":
        """A copy with the given fields replaced."""
        return eqx.tree_at(lambda m: [getattr(m, k) for k in changes], self, list(changes.values()))

    def constraint_rows(self) -> list[tuple[str, str, str, int, int, int]]:
        """Static layout of the rows of Phi: (name, family, kind, body_i, body_j, nequations) per
        constraint entry in row order; kind is "joint" or "driver"."""
        rows = []
        for kind, groups in (("joint", self.joints), ("driver", self.drivers)):
            for g in groups:
                for name, bi, bj in zip(g.names, g.body_i, g.body_j):
                    rows.append((name, g.family, kind, bi, bj, g.nequations))
        return rows

    def row_names(self) -> list[str]:
        """Name of the constraint owning each scalar row of Phi (length nconstraints)."""
        return [name for name, *_, neq in self.constraint_rows() for _ in range(neq)]

    def mass_diagonal(self) -> Float[Array, "3*nbody"]:
        """Diagonal of M, (3 nbody,): [m_1, m_1, J_1, m_2, ...]."""
        return jnp.stack([self.mass, self.mass, self.inertia], -1).reshape(-1)

    def __repr__(self):
        """First line: counts; then aligned tables of bodies, joints, drivers and forces."""
        bodies = ["ground", *self.body_names]
        lines = [f"Model: {self.nbody} bodies, {self.nconstraints} constraint equations, {self.ndof} dof"]
        if any(isinstance(x, jax.core.Tracer) for x in (self.mass, self.inertia, self.q0)):
            rows = [(name,) for name in self.body_names]  # values unknown while tracing
            lines += _table("bodies", ("name",), rows)
        else:
            rows = [(name, f"{m:.6g}", f"{j:.6g}", *(f"{v:.4g}" for v in q))
                    for name, m, j, q in zip(self.body_names, np.asarray(self.mass), np.asarray(self.inertia), np.asarray(self.q0))]  # fmt: skip
            lines += _table("bodies", ("name", "mass kg", "inertia kg m^2", "x0 m", "y0 m", "phi0 rad"), rows)
        for kind, title in (("joint", "joints"), ("driver", "drivers")):
            merged = {}  # entries sharing a name (an absolute joint fixing x, y, phi) as one row
            for name, family, k, bi, bj, neq in self.constraint_rows():
                if k == kind:
                    merged.setdefault((name, family, f"{bodies[bi]} - {bodies[bj]}"), []).append(neq)
            rows = [(*key, str(sum(neqs))) for key, neqs in merged.items()]
            lines += _table(title, ("name", "type", "bodies", "equations"), rows)
        rows = [(f.name, type(f).__name__, " - ".join(bodies[b] for b in _force_bodies(f))) for f in self.forces]
        lines += _table("forces", ("name", "type", "bodies"), rows)
        return "\n".join(lines)


def _force_bodies(force) -> list[int]:
    """Body indices a force element acts on (its `body`, `body_i`, `body_j` fields)."""
    return [getattr(force, a) for a in ("body", "body_i", "body_j") if isinstance(getattr(force, a, None), int)]


def _table(title: str, header: tuple[str, ...], rows: list[tuple[str, ...]]) -> list[str]:
    """Lines of an aligned text table under `title` (none when there are no rows)."""
    if not rows:
        return []
    widths = [max(len(r[k]) for r in [header, *rows]) for k in range(len(header))]
    fmt = "    " + "  ".join(f"{{:<{w}}}" for w in widths)
    return [f"  {title} ({len(rows)}):", fmt.format(*header).rstrip(), *(fmt.format(*r).rstrip() for r in rows)]
