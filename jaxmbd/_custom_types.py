"""Array annotations of the public API (jaxtyping), for readers and the type checker.

They are never checked at run time. Shapes name their axes: `nbody` bodies (the ground not
included), `k` constraints or elements of one family, `ns` saved instants.
"""

from jaxtyping import Array, ArrayLike, Bool, Float

#: A time (s), tolerance or other real number: a Python float or a 0-d array (traced under jit).
RealScalarLike = float | Float[ArrayLike, ""]
#: Body coordinates or their rates, one row [x m, y m, phi rad] per body (ground not included).
BodyArray = Float[Array, "nbody 3"]
#: The same rows with the ground's first (augmented arrays of force elements), (nbody + 1, 3).
AugmentedBodyArray = Float[Array, "nbody+1 3"]
#: The rows of the k constraints or elements of one family, taken from augmented body arrays.
FamilyBodies = Float[Array, "k 3"]
#: A boolean flag, possibly traced.
BoolScalar = Bool[Array, ""]

__all__ = ["Array", "ArrayLike", "AugmentedBodyArray", "BodyArray", "BoolScalar", "FamilyBodies", "Float", "RealScalarLike"]
