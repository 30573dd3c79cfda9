"""The 3-D drawings write figures, and the link expansion of mode shapes is the rigid-body motion."""

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np

from jaxupdate.modal._analysis import modal_analysis
from jaxupdate.report._plots import frame_drawing
from jaxupdate.report._plots3d import mode_shapes3d, node_translations
from jaxupdate.model._frames import frame_affine_model
from jaxupdate.examples.tower import tower_nominal


def test_drawings_are_written(tmp_path):
    spec = tower_nominal(n_storeys=2)
    frame_drawing(tmp_path / "f.png", spec, {"X12": "X12.EA -0.6"}, {209: "mass.209"}, "localized")
    model = frame_affine_model(spec, params=[])
    md = modal_analysis(model, count=4)
    mode_shapes3d(tmp_path / "m.png", spec, model.dof_labels, md.elastic_shapes, md.elastic_frequencies_hz)
    assert (tmp_path / "f.png").stat().st_size > 10_000 and (tmp_path / "m.png").stat().st_size > 10_000


def test_dependent_nodes_follow_their_master():
    spec = tower_nominal(n_storeys=1)
    model = frame_affine_model(spec, params=[])
    shape = np.zeros(model.n_dof)
    shape[model.dof_labels.index("101:rz")] = 0.01  # the floor turns about its corner 1
    u = node_translations(spec, model.dof_labels, shape)
    np.testing.assert_allclose(u[103], [-0.01 * 3.0, 0.01 * 4.0, 0.0])  # r x d, d = (4, 3, 0)
    np.testing.assert_allclose(u[101], 0.0)
