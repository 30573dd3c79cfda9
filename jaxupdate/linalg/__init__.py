"""Linear algebra on matrices: generalized eigensolves in JAX and on the host (LAPACK), pinned and banded solves.

It knows matrices, not structures; the models build their eigenproblems with it.
"""
