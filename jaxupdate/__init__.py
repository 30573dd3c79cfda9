"""jaxupdate: finite-element model updating in structural dynamics, written in JAX.

The library never changes JAX's configuration; enable float64 first:
`jax.config.update("jax_enable_x64", True)` (the `jaxupdate` command does).

The names below come in three layers (see `docs/architecture.md`):

- **workflows**: one call from a model and measured data to a result
  (`correlate`, `localize`, `correct`, `update`, `sample_posterior`, `identify`, `study`) and the
  result types;
- **building blocks**: the model and data types, their construction and
  checks, the problem a fit solves (`ModalProblem`, `fit_parameters`), mode
  tracking, pairing and correlation measures, FRF synthesis, text tables;
- **kernels**: the numerical methods underneath (eigensolves, Nelson's rule,
  sensitivity matrices, the paper's fuzzy selection).

Besides these: `jaxupdate.io` (file readers and writers), `jaxupdate.plots`
(figures, matplotlib imported on first use), `jaxupdate.cli` (the command line
as a function) and `jaxupdate.examples` (the bundled structures).
"""

from importlib.metadata import PackageNotFoundError, version

# --- workflows ----------------------------------------------------------------------------------
from .updating._correction import correct as correct
from .updating._correction import CorrectionResult as CorrectionResult
from .data._identify import identify as identify
from .data._identify import IdentifiedModes as IdentifiedModes
from .updating._localization import localize as localize
from .updating._localization import LocalizationResult as LocalizationResult
from .updating._posterior import Posterior as Posterior
from .updating._posterior import sample_posterior as sample_posterior
from .study._study import Study as Study
from .study._run import local_cluster as local_cluster
from .study._run import study as study
from .study._run import StudyResult as StudyResult
from .updating._update import default_hold_out as default_hold_out
from .updating._update import update as update
from .updating._update import UpdateResult as UpdateResult
from .correlation._correlate import correlate as correlate
from .correlation._correlate import Correlation as Correlation

# --- building blocks ----------------------------------------------------------------------------
# models and their construction
from .model._affine import AbstractAffineModel as AbstractAffineModel
from .model._affine import AffineModel as AffineModel
from .model._affine import make_affine as make_affine
from .model._frame import FrameSpec as FrameSpec
from .model._frame import validate as validate_frame
from .model._frame3d import Frame3DSpec as Frame3DSpec
from .model._frame3d import validate3d as validate_frame3d
from .model._loaded import LoadedModel as LoadedModel
from .model._limits import DEFAULT_PRIORS as DEFAULT_PRIORS
from .model._limits import Limits as Limits
from .model._sparse import make_sparse_affine as make_sparse_affine
from .model._frames import select_model as select_model
from .model._frames import sparse_frame_affine_model as sparse_frame_affine_model
from .model._sparse import sparse_from_dense as sparse_from_dense
from .model._sparse import SparseAffineModel as SparseAffineModel
from .model._structure import assemble as assemble
from .model._frames import candidate_names as candidate_names
from .model._structure import Frame2D as Frame2D
from .model._frames import frame_affine_model as frame_affine_model
from .model._structure import frame_from_spec as frame_from_spec

# measured data
from .data._frf_data import MeasuredFRF as MeasuredFRF
from .data._identify import HALF_WIDTH_SIGMAS as HALF_WIDTH_SIGMAS
from .data._identify import INTERVAL_COVERAGE as INTERVAL_COVERAGE
from .data._measured import MeasuredModes as MeasuredModes
from .model._loaded import sensor_indices as sensor_indices

# modes, problems and fits
from .updating._batch import batched_fit as batched_fit
from .updating._batch import batched_sensitivity as batched_sensitivity
from .updating._correction import fit_parameters as fit_parameters
from .correlation._distance import ModalProblem as ModalProblem
from .modal._analysis import eigenpairs as eigenpairs
from .modal._analysis import modal_analysis as modal_analysis
from .modal._analysis import Modes as Modes
from .model._sparse import sparse_eigenpairs as sparse_eigenpairs
from .modal._tracked import tracked_modes as tracked_modes

# correlation, FRFs and tables
from .correlation._table import correlation_table as correlation_table
from .modal._pairing import pair_modes as pair_modes
from .modal._pairing import Pairing as Pairing
from .correlation._frac import frac as frac
from .correlation._frf import frequency_grid as frequency_grid
from .correlation._frf import receptance as receptance
from .modal._mac import auto_mac as auto_mac
from .modal._mac import comac as comac
from .modal._mac import frequency_error_pct as frequency_error_pct
from .modal._mac import mac as mac
from .modal._mac import modal_scale_factor as modal_scale_factor
from .modal._mac import shape_error_pct as shape_error_pct
from .modal._mac import shape_norm_error_pct as shape_norm_error_pct
from .base._tables import table as table

# precision and errors
from .base._config import check_x64 as check_x64
from .base._config import enable_x64 as enable_x64
from .base._errors import InputError as InputError
from .base._errors import NumericalError as NumericalError

# --- kernels ------------------------------------------------------------------------------------
from .linalg._eigen import condensed_eigh as condensed_eigh
from .linalg._eigen import generalized_eigh as generalized_eigh
from .updating._fuzzy import fuzzy_selection as fuzzy_selection
from .linalg._host import sign_normalize as sign_normalize
from .modal._nelson import mode_subset as mode_subset
from .modal._sensitivity import residual_vector as residual_vector
from .modal._sensitivity import sensitivity_array as sensitivity_array
from .modal._sensitivity import sensitivity_matrix as sensitivity_matrix
from .modal._sensitivity import SensitivityMatrix as SensitivityMatrix

__all__ = [
    # workflows
    "correct",
    "CorrectionResult",
    "identify",
    "IdentifiedModes",
    "localize",
    "LocalizationResult",
    "Posterior",
    "sample_posterior",
    "Study",
    "local_cluster",
    "study",
    "StudyResult",
    "default_hold_out",
    "update",
    "UpdateResult",
    "correlate",
    "Correlation",
    # building blocks
    # models and their construction
    "AbstractAffineModel",
    "AffineModel",
    "make_affine",
    "FrameSpec",
    "validate_frame",
    "Frame3DSpec",
    "validate_frame3d",
    "LoadedModel",
    "Limits",
    "DEFAULT_PRIORS",
    "make_sparse_affine",
    "select_model",
    "sparse_frame_affine_model",
    "sparse_from_dense",
    "SparseAffineModel",
    "assemble",
    "candidate_names",
    "Frame2D",
    "frame_affine_model",
    "frame_from_spec",
    # measured data
    "MeasuredFRF",
    "HALF_WIDTH_SIGMAS",
    "INTERVAL_COVERAGE",
    "MeasuredModes",
    "sensor_indices",
    # modes, problems and fits
    "batched_fit",
    "batched_sensitivity",
    "fit_parameters",
    "ModalProblem",
    "eigenpairs",
    "modal_analysis",
    "Modes",
    "sparse_eigenpairs",
    "tracked_modes",
    # correlation, FRFs and tables
    "correlation_table",
    "pair_modes",
    "Pairing",
    "frac",
    "frequency_grid",
    "receptance",
    "auto_mac",
    "comac",
    "frequency_error_pct",
    "mac",
    "modal_scale_factor",
    "shape_error_pct",
    "shape_norm_error_pct",
    "table",
    # precision and errors
    "check_x64",
    "enable_x64",
    "InputError",
    "NumericalError",
    # kernels
    "condensed_eigh",
    "generalized_eigh",
    "fuzzy_selection",
    "sign_normalize",
    "mode_subset",
    "residual_vector",
    "sensitivity_array",
    "sensitivity_matrix",
    "SensitivityMatrix",
]

try:
    __version__ = version("jaxupdate")
except PackageNotFoundError:  # pragma: no cover - source tree without install
    __version__ = "0.0.0"
