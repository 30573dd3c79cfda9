"""Array type aliases with named axes (jaxtyping)."""

from jaxtyping import Array, Float, Int

Matrix = Float[Array, "dof dof"]
Vector = Float[Array, " dof"]
Shapes = Float[Array, "dof mode"]
Eigenvalues = Float[Array, " mode"]
Params = Float[Array, " param"]
Sensitivity = Float[Array, "row param"]

__all__ = ["Array", "Float", "Int", "Matrix", "Vector", "Shapes", "Eigenvalues", "Params", "Sensitivity"]
