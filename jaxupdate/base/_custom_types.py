"""Array type aliases with named axes (jaxtyping)."""

from jaxtyping import Array, Float

#: Mode shapes, one column per mode (as in sdypy's `MAC(phi_X, phi_A)`).
Shapes = Float[Array, "dof mode"]

__all__ = ["Array", "Float", "Shapes"]
