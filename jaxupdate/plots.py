"""Figures of results (PNG files); matplotlib is imported on the first drawing, not with the package.

Each function draws one figure from arrays or result fields and writes it
atomically to `path`.
"""

from .report._plots import frame_changes as frame_changes
from .report._plots import frame_drawing as frame_drawing
from .report._plots import frequency_errors as frequency_errors
from .report._plots import frf_overlay as frf_overlay
from .report._plots import mac_matrices as mac_matrices
from .report._plots import membership_triangles as membership_triangles
from .report._plots import mode_shapes as mode_shapes
from .report._plots import per_mode_comparison as per_mode_comparison
from .report._plots import selection_path as selection_path
