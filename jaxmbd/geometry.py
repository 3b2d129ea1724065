"""Planar rotation helpers, public: the ones the engine uses, for every layer above it.

All angles are in rad, counter-clockwise positive; vectors are planar (..., 2) in any unit (the
result carries the same). Each function works on JAX arrays (traceable and differentiable: it
computes with `jax.numpy` when any argument is a JAX array, traced ones included) and on NumPy
arrays, lists and floats (it then computes with NumPy and returns a float64 NumPy array, for
host-side code such as model builders, readers and plots).

- `rotation_matrix(phi)`: A(phi) = [[cos phi, -sin phi], [sin phi, cos phi]], (..., 2, 2) from
  angles (...,).
- `rotate(phi, v)`: A(phi) v, (..., 2), for angles (...,) and vectors (..., 2) (broadcast).
- `perpendicular(v)`: v turned by +90 degrees, [-v_y, v_x], (..., 2); the derivative of
  A(phi) s by phi is perpendicular(A(phi) s).
- `cross(a, b)`: planar cross product a_x b_y - a_y b_x, (...,).
"""

from ._math import cross as cross
from ._math import perp as perpendicular
from ._math import rotate as rotate
from ._math import rotation as rotation_matrix

__all__ = ["cross", "perpendicular", "rotate", "rotation_matrix"]
