"""The `units` key (contract v1.1): one structure in SI, N-mm-t and kip-ft-s gives one answer.

The frame is the Bathe-Wilson frame's member set (Bathe & Wilson 1972: E =
432000 kip/ft^2, A = 3 ft^2, I = 1 ft^4, a mass density of 1 kip s^2/ft^4,
lumped in the published frame, bays of 20 ft, storeys of 10 ft), reduced to two bays and two storeys
so that it localizes in seconds; the full 10 x 9 frame is checked against
the eigenvalues Bathe & Wilson publish. The SI and N-mm-t files are the same
numbers converted exactly (1 ft = 0.3048 m, 1 kip = 4448.2216152605 N).
"""

import json

import numpy as np
import pytest

from jaxupdate import MeasuredModes, frame_affine_model, modal_analysis
from jaxupdate.base._errors import InputError
from jaxupdate.updating._localization import localize
from jaxupdate.model._loaded import LoadedModel
from jaxupdate.base._units import unit_of
from jaxupdate.examples.garteur import add_noise
from jaxupdate.io import read_model_file, write_model_file

FT, KIP = 0.3048, 4448.2216152605
KIP_SLUG = KIP / FT  # kg in one kip s^2/ft
#: (length, stress, density, area, inertia, mass) of one unit of each system, in SI.
SCALES = {
    "consistent": (FT, KIP / FT**2, KIP_SLUG / FT**3, FT**2, FT**4, KIP_SLUG),
    "SI": (1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
    "N-mm-t": (1e-3, 1e6, 1e12, 1e-6, 1e-12, 1e3),
}
HIDDEN_NODE_MASS_KIPSLUG = 15.0  # kip s^2/ft, at the top of the middle column


def frame_text(units: str, bays: int = 2, storeys: int = 2, n_per: int = 2, mass: str = "consistent") -> str:
    """The frame as a TOML model file in `units` (members split in `n_per` elements)."""
    L, S, R, A, I, _ = (np.array(SCALES["consistent"]) / np.array(SCALES[units])).tolist()
    grid = {(i, j): 1 + i + (bays + 1) * j for j in range(storeys + 1) for i in range(bays + 1)}
    nodes = [[nid, 20.0 * i * L, 10.0 * j * L] for (i, j), nid in grid.items()]
    nxt = len(nodes) + 1
    elements, subdomains, eid = [], {}, 1

    def member(a, b, name, sec):
        nonlocal nxt, eid
        (xa, ya), (xb, yb) = nodes[a - 1][1:], nodes[b - 1][1:]
        chain = [a]
        for k in range(1, n_per):
            t = k / n_per
            nodes.append([nxt, xa + t * (xb - xa), ya + t * (yb - ya)])
            chain.append(nxt)
            nxt += 1
        chain.append(b)
        ids = []
        for p, q in zip(chain[:-1], chain[1:]):
            elements.append([eid, p, q, "concrete", sec])
            ids.append(eid)
            eid += 1
        subdomains[name] = ids

    for j in range(storeys):
        for i in range(bays + 1):
            member(grid[i, j], grid[i, j + 1], f"C{j + 1}{i + 1}", "member")
    for j in range(1, storeys + 1):
        for i in range(bays):
            member(grid[i, j], grid[i + 1, j], f"B{j}{i + 1}", "member")
    lines = [
        'format = "jaxupdate.model/1"',
        f'name = "Bathe-Wilson frame, {bays} x {storeys}"',
        'kind = "frame2d"',
        f'mass = "{mass}"',
        "" if units == "SI" else f'units = "{units}"',
        "nodes = " + repr(nodes),
        "elements = " + repr(elements).replace("'", '"'),
        "supports = " + repr([[grid[i, 0], "ux uy rz"] for i in range(bays + 1)]).replace("'", '"'),
        "[materials.concrete]",
        f"E = {432000.0 * S!r}",
        f"rho = {1.0 * R!r}",
        "[sections.member]",
        f"A = {3.0 * A!r}",
        f"I = {1.0 * I!r}",
        "[subdomains]",
    ] + [f"{k} = {v!r}" for k, v in subdomains.items()]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    folder = tmp_path_factory.mktemp("units")
    out = {}
    for units in SCALES:
        path = folder / f"frame_{units}.toml"
        path.write_text(frame_text(units))
        out[units] = read_model_file(path)
    return out


def test_the_units_key_is_read_and_written_back(models, tmp_path):
    for units, spec in models.items():
        assert spec.units == units
        write_model_file(spec, tmp_path / "again.toml")
        assert read_model_file(tmp_path / "again.toml").units == units


def test_same_frequencies_in_every_system(models):
    f = {u: modal_analysis(frame_affine_model(s, params=[]), count=10).elastic_frequencies_hz for u, s in models.items()}
    for units in ("SI", "N-mm-t"):
        np.testing.assert_allclose(f[units], f["consistent"], rtol=1e-10, atol=0)
    # and against scipy on the kip-ft model's own matrices
    import scipy.linalg

    K, M = (np.asarray(x) for x in frame_affine_model(models["consistent"], params=[]).matrices())
    w2 = scipy.linalg.eigh(K, M, eigvals_only=True)[:10]
    np.testing.assert_allclose(f["consistent"], np.sqrt(w2) / (2 * np.pi), rtol=1e-9)


def test_full_bathe_wilson_frame_matches_the_published_eigenvalues(tmp_path):
    # Bathe & Wilson (1972), Int. J. Numer. Meth. Eng. 6, 213-226: the 10-bay,
    # 9-storey frame's lowest eigenvalues omega^2 = 0.589541, 5.52696, 16.5879 (rad/s)^2
    # (lumped mass, one element per member).
    path = tmp_path / "bw.toml"
    path.write_text(frame_text("consistent", bays=10, storeys=9, n_per=1, mass="lumped"))
    f = modal_analysis(frame_affine_model(read_model_file(path), params=[]), count=3).elastic_frequencies_hz
    np.testing.assert_allclose((2 * np.pi * f) ** 2, [0.589541, 5.52696, 16.5879], rtol=2e-5)


def _measured(spec_si, seed):
    """Test data of the SI frame with a stiffness loss and an added mass, translations only.

    Translations scale alike in every length unit, so the same shapes stand
    for the test in each system (a rotation would not).
    """
    mass_node = 1 + 1 + 3 * 2  # top of the middle column
    names = ["C11.EI", f"mass.{mass_node}"]
    truth = frame_affine_model(spec_si, params=names)
    md = modal_analysis(truth, np.array([-0.3, HIDDEN_NODE_MASS_KIPSLUG * KIP_SLUG]), count=8)
    fixed = spec_si.fixed
    sensors = [(n, d) for n, _, _ in spec_si.nodes if not fixed.get(n) for d in ("ux", "uy")][::2]
    rows = [truth.dof_index(f"{n}:{d}") for n, d in sensors]
    f, z = add_noise(md.elastic_frequencies_hz, md.elastic_shapes[rows], 0.2, 2.0, np.random.default_rng(seed))
    return MeasuredModes(sensors=tuple(sensors), frequencies_hz=f, shapes=z, frequency_pct=0.1, shape_pct=2.0)


@pytest.mark.slow
def test_same_localization_in_every_system(models):
    measured = _measured(models["SI"], seed=3)
    results = {}
    for units, spec in models.items():
        model = LoadedModel(frame_affine_model(spec, kinds=("EI", "mass")), spec, f"frame_{units}.toml")
        results[units] = localize(model, measured, "stepwise")
    ref = results["SI"]
    assert set(ref.selected[:2]) == {"C11.EI", "mass.8"}
    for units, res in results.items():
        assert res.selected == ref.selected, units
        mass_scale = SCALES[units][5]  # kg per unit of mass of the system
        for name, v, v_si in zip(res.selected, res.values, ref.values):
            scale = mass_scale if name.startswith("mass.") else 1.0
            assert v * scale == pytest.approx(v_si, rel=1e-6, abs=1e-9), (units, name)
    k = ref.selected.index("mass.8")
    assert ref.values[k] == pytest.approx(HIDDEN_NODE_MASS_KIPSLUG * KIP_SLUG, rel=0.15)


def test_units_are_named_in_each_system():
    assert unit_of("mass.3", "SI") == "kg" and unit_of("mass.3", "N-mm-t") == "t"
    assert unit_of("spring.1.rz", "SI") == "N m/rad" and unit_of("spring.1.ux", "N-mm-t") == "N/mm"
    assert unit_of("spring.1.rz", "N-mm-t") == "N mm/rad"
    assert unit_of("mass.3", "consistent") == "mass (model units)"
    assert unit_of("spring.1.uy", "consistent") == "force/length (model units)"
    assert unit_of("C1.EI", "N-mm-t") == "relative change"


@pytest.mark.parametrize(
    "units, old, new, words",
    [
        # an undeclared N-mm-t model: the refusal says how to declare it
        ("SI", "E = 20684271", "E = 210000.0", ['units = "N-mm-t"', 'units = "consistent"', "MPa"]),
        # N-mm-t with E in Pa, rho in kg/m^3
        ("N-mm-t", "E = 20684", "E = 2.1e11", ["given in Pa", "MPa"]),
        ("N-mm-t", "rho = 5.1", "rho = 7850.0", ["kg/m^3", "t/mm^3"]),
        # N-mm-t with E in GPa
        ("N-mm-t", "E = 20684", "E = 0.21", ["implausibly small", "GPa"]),
        # consistent: magnitudes pass, signs do not
        ("consistent", "E = 432000.0", "E = -432000.0", ["must be positive"]),
        ("consistent", "rho = 1.0", "rho = nan", ["finite"]),
    ],
)
def test_plausibility_is_scaled_to_the_system(tmp_path, units, old, new, words):
    text = frame_text(units)
    line = next(l for l in text.splitlines() if l.startswith(old))
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(line, new))
    with pytest.raises(InputError) as exc:
        read_model_file(path)
    message = exc.value.one_line()
    assert str(path) in message and "materials.concrete" in message
    for w in words:
        assert w in message, message


def test_consistent_units_take_any_magnitude(tmp_path):
    # E = 432000 would be refused as SI ("given in MPa?"); declared consistent it passes
    text = frame_text("consistent")
    path = tmp_path / "c.toml"
    path.write_text(text)
    assert read_model_file(path).units == "consistent"
    path.write_text(text.replace('units = "consistent"', 'units = "imperial"'))
    with pytest.raises(InputError, match="units"):
        read_model_file(path)


def test_cli_reads_each_system_and_refuses_an_undeclared_one(models, tmp_path, capsys):
    from jaxupdate.cli._main import main

    out = {}
    for units in SCALES:
        path = tmp_path / f"{units}.toml"
        path.write_text(frame_text(units))
        assert main(["modes", str(path), "--count", "4", "--json", str(tmp_path / f"{units}.json")]) == 0
        out[units] = [m["frequency_hz"] for m in json.loads((tmp_path / f"{units}.json").read_text())["modes"]]
    np.testing.assert_allclose(out["N-mm-t"], out["SI"], rtol=1e-10)
    np.testing.assert_allclose(out["consistent"], out["SI"], rtol=1e-10)
    capsys.readouterr()
    bad = tmp_path / "undeclared.toml"
    bad.write_text(frame_text("N-mm-t").replace('units = "N-mm-t"', ""))
    assert main(["modes", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and 'units = "N-mm-t"' in err[0], err
