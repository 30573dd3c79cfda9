"""Report generation: files exist, images are non-empty PNGs, the HTML refers to them."""

import re

import numpy as np

from jaxupdate._report import ReportData, write_report

from _frames import portal


def test_report_files(tmp_path):
    spec = portal(2, pinned=True)
    pairs_b = [{"test": k, "model": k, "f_test_hz": 10.0 * k, "f_model_hz": 11.0 * k, "frequency_error_pct": 10.0, "mac": 0.9, "shape_error_pct": 30.0} for k in (1, 2, 3)]
    pairs_a = [{**r, "f_model_hz": 10.01 * r["test"], "frequency_error_pct": 0.1, "mac": 0.999, "shape_error_pct": 3.0} for r in pairs_b]
    f = np.linspace(1, 40, 200)
    data = ReportData(
        title="test report",
        summary=["one line"],
        selected=[{"name": "C1.EI", "value": -0.3, "std": 0.01, "unit": "relative"}],
        before_pairs=pairs_b,
        after_pairs=pairs_a,
        mac_before=np.eye(3) * 0.9,
        mac_after=np.eye(3),
        held_out=[3],
        path_names=["C1.EI", "mass.3"],
        path_values=np.array([0.5, 0.1]),
        true_names={"C1.EI"},
        fuzzy_cuts={"C1.EI": np.stack([np.linspace(-0.4, -0.3, 11), np.linspace(-0.2, -0.3, 11)], axis=1)},
        alphas=np.linspace(0, 1, 11),
        frf_hz=f,
        frf_curves={"test": 1 / (100 - f**2 + 1j * f), "initial": 1 / (121 - f**2 + 1j * f)},
        frf_title="sensor 3:ux",
        spec=spec,
        highlight={"C1": "C1.EI"},
        highlight_nodes={3: "mass.3"},
    )
    index = write_report(tmp_path / "report", data)
    text = index.read_text()
    images = re.findall(r"src='([^']+)'", text)
    assert set(images) == {"mac.png", "frequency_errors.png", "per_mode.png", "frf.png", "selection.png", "fuzzy.png", "frame.png"}
    for name in images:
        blob = (tmp_path / "report" / name).read_bytes()
        assert blob.startswith(b"\x89PNG") and len(blob) > 5000
    assert "C1.EI" in text and "held out" in text
    # nothing left behind but the report folder
    assert [p.name for p in tmp_path.iterdir()] == ["report"]


def story_report(folder):
    """A report with every story part: summary block, flags, grouped warnings, changes, shapes."""
    spec = portal(2, pinned=True)
    pairs_b = [{"test": k, "model": k, "f_test_hz": 10.0 * k, "f_model_hz": 11.0 * k, "frequency_error_pct": 10.0, "mac": 0.9, "shape_error_pct": 30.0} for k in (1, 2, 3, 4)]
    pairs_a = [{**r, "frequency_error_pct": 0.1, "mac": 0.999, "shape_error_pct": 3.0} for r in pairs_b]
    rng = np.random.default_rng(0)
    z = rng.normal(size=(6, 4))
    data = ReportData(
        title="story report " + "x" * 150,  # a long title must wrap, not overflow
        summary=["Method: stepwise."],
        selected=[{"name": "C1.EI", "value": 0.76, "std": 0.01, "unit": "relative change"},
                  {"name": "mass.3", "value": 12.0, "std": 0.5, "unit": "t"}],
        before_pairs=pairs_b, after_pairs=pairs_a, mac_before=np.eye(4) * 0.9, mac_after=np.eye(4),
        held_out=[4], spec=spec,
        story=[("What the model gets wrong", "The initial model's frequencies: mode 1 10.0 % too high."), ("Gain", "used modes ...")],
        flags=[{"name": "C1.EI", "value": 0.76, "why": "stiffness +76 %: more than +50 % above the model"}],
        warning_groups=[("collinear candidates", ["mass.5, mass.9", "C1.EA, C2.EA"]), ("other", ["something else"])],
        changes={"C1": (0.76, "C1 EI +76 %"), "B1": (-0.2, "B1 EA -20 %")},
        extensions={3: [("mass", "mass.3 = 12 t")], 1: [("spring", "spring.1.rz")], 2: [("mass-alternative", "mass.2?")]},
        alternatives={"C2"},
        mode_panels=[(f"test {k + 1}", z[:, k], 0.9 * z[:, k], z[:, k]) for k in range(4)],
        sensor_labels=[f"{n}:ux" for n in range(6)],
    )
    return write_report(folder, data)


def test_story_report(tmp_path):
    text = story_report(tmp_path / "report").read_text()
    body = text.split("<body>", 1)[1]
    # the summary block comes first, right after the title
    assert body.index("id='summary'") < body.index("<h2>")
    assert "Implausible identified values" in text and "more than +50 %" in text
    assert text.count("<details>") == 3 and "candidates the data cannot tell apart" in text
    images = re.findall(r"src='([^']+)'", text)
    assert images[:2] == ["changes.png", "shapes.png"] and "frame.png" not in images
    for name in images:
        assert (tmp_path / "report" / name).read_bytes().startswith(b"\x89PNG")
