"""File input and output: model files, matrix models, measured modes (JSON, Universal File 55), FRFs (.npz, Universal File 58), study files.

Readers build the core types (`jaxupdate.LoadedModel`, `jaxupdate.MeasuredModes`);
nothing outside `io` imports from here but the command line.
"""

from ._frf import read_frf as read_frf
from ._frf import read_measured as read_measured
from ._frf import write_frf as write_frf
from ._load import load_model as load_model
from ._matrix_model import read_matrix_model as read_matrix_model
from ._matrix_model import write_matrix_model as write_matrix_model
from ._model_file import read_model_file as read_model_file
from ._model_file import spec_from_dict as spec_from_dict
from ._model_file import spec_to_dict as spec_to_dict
from ._model_file import write_model_file as write_model_file
from ._modes import read_modes as read_modes
from ._modes import write_modes as write_modes
from ._modes_json import read_modes_json as read_modes_json
from ._modes_json import write_modes_json as write_modes_json
from ._modes_uff import read_modes_uff as read_modes_uff
from ._modes_uff import write_modes_uff as write_modes_uff
from ..study._file import read_study as read_study
