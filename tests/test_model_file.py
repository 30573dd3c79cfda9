"""Model files and matrix models: round trips and refusals."""

import json
import warnings

import numpy as np
import pytest
import scipy.io
import scipy.sparse as sp

from jaxupdate import InputError, frame_affine_model
from jaxupdate.examples import garteur_nominal
from jaxupdate.io import load_model, read_matrix_model, read_model_file, spec_to_dict, write_matrix_model, write_model_file

from _frames import portal

GOOD = """
format = "jaxupdate.model/1"
name = "portal frame"
kind = "frame2d"
mass = "consistent"
nodes = [[1, 0.0, 0.0], [2, 0.0, 1.5], [3, 2.0, 1.5], [4, 2.0, 0.0]]
elements = [[1, 1, 2, "steel", "column"], [2, 2, 3, "steel", "column"], [3, 3, 4, "steel", "column"]]
supports = [[1, "ux uy rz"], [4, "ux uy"]]
springs = [[4, "rz", 1.0e6]]
point_masses = [[3, 2.5]]

[materials.steel]
E = 2.1e11
rho = 7850.0

[sections.column]
A = 6.0e-3
I = 7.56e-6

[subdomains]
C1 = [1]
B1 = [2, 3]
"""


def write(tmp_path, text, name="model.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_round_trip(tmp_path, suffix):
    for spec in (read_model_file(write(tmp_path, GOOD)), portal(3, pinned=True), garteur_nominal()):
        out = tmp_path / f"again{suffix}"
        write_model_file(spec, out)
        back = read_model_file(out)
        assert spec_to_dict(back) == spec_to_dict(spec)
        K1, M1 = frame_affine_model(spec, params=[]).matrices()
        K2, M2 = frame_affine_model(back, params=[]).matrices()
        np.testing.assert_array_equal(K1, K2)
        np.testing.assert_array_equal(M1, M2)


def test_reads_contract_example(tmp_path):
    spec = read_model_file(write(tmp_path, GOOD))
    assert spec.name == "portal frame" and len(spec.nodes) == 4
    model = frame_affine_model(spec)
    # pin with rz free at node 4 makes spring.4.rz a candidate; node 1 is clamped
    assert "spring.4.rz" in model.param_names
    assert not any(n.startswith("spring.1.") for n in model.param_names)
    assert {"C1.EA", "C1.EI", "C1.rhoA", "B1.EI", "mass.2", "mass.3"} <= set(model.param_names)


BROKEN = [
    ("syntax", GOOD.replace('name = "portal frame"', "name = portal frame"), "TOML syntax error", None),
    ("unknown node", GOOD.replace('[3, 3, 4, "steel"', '[3, 3, 9, "steel"'), "unknown node 9", "elements[2]"),
    ("unknown section", GOOD.replace('[2, 2, 3, "steel", "column"]', '[2, 2, 3, "steel", "beam"]'), "unknown section", "elements[1]"),
    ("unknown material", GOOD.replace('[2, 2, 3, "steel"', '[2, 2, 3, "alu"'), "unknown material", "elements[1]"),
    ("negative area", GOOD.replace("A = 6.0e-3", "A = -6.0e-3"), "must be positive", "sections.column.A"),
    ("zero inertia", GOOD.replace("I = 7.56e-6", "I = 0.0"), "must be positive", "sections.column.I"),
    ("E in MPa", GOOD.replace("E = 2.1e11", "E = 2.1e5"), "MPa", "materials.steel.E"),
    ("zero length", GOOD.replace('[3, 3, 4, "steel"', '[3, 3, 3, "steel"'), "zero length", "elements[2]"),
    ("coincident nodes", GOOD.replace("[4, 2.0, 0.0]", "[4, 2.0, 1.5]"), "same coordinates", "nodes[3]"),
    ("duplicate node", GOOD.replace("[4, 2.0, 0.0]", "[3, 2.0, 0.0]"), "duplicate node id 3", "nodes[3]"),
    ("duplicate element", GOOD.replace('[3, 3, 4, "steel"', '[2, 3, 4, "steel"'), "duplicate element id 2", "elements[2]"),
    ("bad format", GOOD.replace("jaxupdate.model/1", "jaxupdate.model/9"), "expected", "format"),
    ("bad dof", GOOD.replace('[4, "ux uy"]', '[4, "ux uz"]'), "unknown DOF", "supports[1]"),
    ("spring on fixed dof", GOOD.replace('[4, "rz", 1.0e6]', '[4, "ux", 1.0e6]'), "fixed by a support", "springs[0]"),
    ("negative point mass", GOOD.replace("[3, 2.5]", "[3, -2.5]"), "must be positive", "point_masses[0]"),
    ("NaN coordinate", GOOD.replace("[2, 0.0, 1.5]", "[2, nan, 1.5]"), "finite number", "nodes[1]"),
    ("string id", GOOD.replace("[2, 0.0, 1.5]", '["2", 0.0, 1.5]'), "positive integer", "nodes[1]"),
    ("short row", GOOD.replace("[2, 0.0, 1.5]", "[2, 0.0]"), "3 entries", "nodes[1]"),
    ("subdomain unknown element", GOOD.replace("B1 = [2, 3]", "B1 = [2, 30]"), "unknown element 30", "subdomains.B1"),
    ("element in two subdomains", GOOD.replace("B1 = [2, 3]", "B1 = [1, 3]"), "already in subdomain", "subdomains.B1"),
    ("kind", GOOD.replace('kind = "frame2d"', 'kind = "shell3d"'), "unsupported kind", "kind"),
    ("mass kind", GOOD.replace('mass = "consistent"', 'mass = "heavy"'), "consistent", "mass"),
]


@pytest.mark.parametrize("case, text, message, field", BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_model_files_are_refused(tmp_path, case, text, message, field):
    path = write(tmp_path, text)
    with pytest.raises(InputError) as info:
        read_model_file(path)
    line = str(info.value)
    assert "\n" not in line
    assert str(path) in line and message in line
    if field:
        assert field in line


def test_unknown_keys_are_warned_about(tmp_path):
    path = write(tmp_path, GOOD.replace('kind = "frame2d"', 'kind = "frame2d"\ncolour = "red"'))
    with pytest.warns(UserWarning, match="colour"):
        read_model_file(path)


def test_missing_and_unknown_type(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_model(tmp_path / "nope.toml")
    with pytest.raises(InputError, match="unknown model type"):
        load_model(write(tmp_path, "x", "model.txt"))


def test_writer_never_overwrites_its_input(tmp_path):
    path = write(tmp_path, GOOD)
    spec = read_model_file(path)
    with pytest.raises(InputError, match="overwrite"):
        write_model_file(spec, path, inputs=[path])
    assert path.read_text() == GOOD
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.toml"]


# --- matrix models --------------------------------------------------------


def shear_building(n=4):
    k = np.array([3.0e6, 2.5e6, 2.0e6, 1.5e6][:n])
    m = np.array([2.0e3, 1.8e3, 1.6e3, 1.2e3][:n])
    Kj = np.zeros((n, n, n))
    for j in range(n):
        e = np.zeros((n, n))
        e[j, j] = 1.0
        if j > 0:
            e[j - 1, j - 1] += 1.0
            e[j, j - 1] = e[j - 1, j] = -1.0
        Kj[:, :, j] = k[j] * e
    return Kj.sum(axis=2), np.diag(m), Kj, [f"storey{j + 1}.k" for j in range(n)], [f"{j + 1}:ux" for j in range(n)]


@pytest.mark.parametrize("suffix", [".npz", ".mat"])
def test_matrix_model_round_trip(tmp_path, suffix):
    K0, M0, Kj, names, labels = shear_building()
    path = tmp_path / f"sb{suffix}"
    write_matrix_model(path, K0, M0, Kj, np.zeros_like(Kj), names, labels)
    model = read_matrix_model(path)
    assert model.param_names == tuple(names) and model.dof_labels == tuple(labels)
    K, M = model.matrices(np.array([0.1, -0.2, 0.0, 0.3]))
    np.testing.assert_allclose(K, K0 + Kj @ np.array([0.1, -0.2, 0.0, 0.3]), rtol=1e-14)
    np.testing.assert_allclose(M, M0)


def test_sparse_mat_with_cell_arrays(tmp_path):
    K0, M0, Kj, names, labels = shear_building()
    cells = np.empty((len(names),), dtype=object)
    for j in range(len(names)):
        cells[j] = sp.csc_matrix(Kj[:, :, j])
    path = tmp_path / "sparse.mat"
    scipy.io.savemat(path, {"K0": sp.csc_matrix(K0), "M0": sp.csc_matrix(M0), "Kj": cells,
                            "param_names": np.array(names, dtype=object), "dof_labels": np.array(labels, dtype=object)})
    model = read_matrix_model(path)
    np.testing.assert_allclose(model.matrices()[0], K0)
    np.testing.assert_allclose(model.influence_dense(2)[0], Kj[:, :, 2])


MATRIX_BROKEN = [
    ("asymmetric K0", lambda d: d.update(K0=d["K0"] + np.triu(np.ones_like(d["K0"]), 1)), "not symmetric", "K0"),
    ("NaN in M0", lambda d: d["M0"].__setitem__((0, 0), np.nan), "NaN", "M0"),
    ("wrong size Kj", lambda d: d.update(Kj=d["Kj"][:3, :3]), "x p array", "Kj"),
    ("label count", lambda d: d.update(dof_labels=d["dof_labels"][:3]), "labels for 4 DOFs", "dof_labels"),
    ("bad label", lambda d: d["dof_labels"].__setitem__(0, "storey1"), "not of the form", "dof_labels[0]"),
    ("names count", lambda d: d.update(param_names=d["param_names"][:2]), "4 influence matrices for 2", "Kj"),
    ("missing M0", lambda d: d.pop("M0"), "missing", "M0"),
    ("negative mass", lambda d: d["M0"].__setitem__((1, 1), -5.0), "negative diagonal", "M0"),
]


@pytest.mark.parametrize("case, corrupt, message, field", MATRIX_BROKEN, ids=[b[0] for b in MATRIX_BROKEN])
def test_broken_matrix_models_are_refused(tmp_path, case, corrupt, message, field):
    K0, M0, Kj, names, labels = shear_building()
    data = {"K0": K0, "M0": M0.copy(), "Kj": Kj, "param_names": np.array(names), "dof_labels": np.array(labels, dtype="<U16")}
    corrupt(data)
    path = tmp_path / "bad.npz"
    np.savez(path, **data)
    with pytest.raises(InputError) as info:
        read_matrix_model(path)
    line = str(info.value)
    assert str(path) in line and message in line and field in line


def test_garbage_matrix_file(tmp_path):
    path = tmp_path / "garbage.npz"
    path.write_bytes(b"not a zip file at all")
    with pytest.raises(InputError, match="cannot read matrix model"):
        read_matrix_model(path)


def test_large_sparse_mat_stays_sparse(tmp_path):
    # A 2500-DOF spring-mass chain as a sparse .mat: read into the sparse path,
    # its lowest frequencies equal a dense LAPACK subset solve of the same matrices.
    import scipy.linalg

    from jaxupdate import modal_analysis

    n = 2500
    k = np.full(n, 1.0e6) * (1 + 0.3 * np.sin(np.arange(n)))
    main = k + np.r_[k[1:], 0.0]
    K0 = sp.diags([main, -k[1:], -k[1:]], [0, 1, -1], format="csc")
    M0 = sp.diags(np.full(n, 2.0), 0, format="csc")
    K1 = sp.coo_matrix(([k[0]], ([0], [0])), shape=(n, n)).tocsc()
    cells = np.empty((1,), dtype=object)
    cells[0] = K1
    path = tmp_path / "chain.mat"
    scipy.io.savemat(path, {"K0": K0, "M0": M0, "Kj": cells, "param_names": np.array(["base.k"], dtype=object),
                            "dof_labels": np.array([f"{j + 1}:ux" for j in range(n)], dtype=object)})
    model = read_matrix_model(path)
    assert not model.dense and model.param_names == ("base.k",)
    f = modal_analysis(model, np.array([0.5]), count=3).elastic_frequencies_hz
    lam = scipy.linalg.eigh((K0 + 0.5 * K1).toarray(), M0.toarray(), subset_by_index=[0, 2], eigvals_only=True)
    np.testing.assert_allclose(f, np.sqrt(lam) / (2 * np.pi), rtol=1e-8)
