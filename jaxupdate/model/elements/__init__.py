"""Finite elements, one module per element type."""

from .frame2d import (
    frame2d_element_matrices as frame2d_element_matrices,
    frame2d_local_matrices as frame2d_local_matrices,
)
