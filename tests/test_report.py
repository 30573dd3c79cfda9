"""Report generation: files exist, images are non-empty PNGs, the HTML refers to them."""

import re

import numpy as np

from jaxupdate.report._report import ReportData, write_report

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


def _small_data(**kw):
    pairs = [{"test": 1, "model": 1, "f_test_hz": 10.0, "f_model_hz": 11.0, "frequency_error_pct": 10.0, "mac": 0.9,
              "shape_error_pct": 30.0}]
    base = dict(title="t", summary=["s"], selected=[], before_pairs=pairs, after_pairs=pairs,
                mac_before=np.eye(1), mac_after=np.eye(1))
    return ReportData(**{**base, **kw})


def test_report_refuses_a_folder_of_the_users_and_rewrites_its_own(tmp_path):
    import pytest

    from jaxupdate.base._errors import InputError
    from jaxupdate.report._report import MARKER

    mine = tmp_path / "site"
    mine.mkdir()
    (mine / "index.html").write_text("<p>my own page</p>")
    with pytest.raises(InputError, match=r"site: --report: the folder holds files not written by jaxupdate"):
        write_report(mine, _small_data())
    assert (mine / "index.html").read_text() == "<p>my own page</p>" and sorted(p.name for p in mine.iterdir()) == ["index.html"]
    # a report folder: written, marked, rewritten; a figure the new report lacks is removed
    rep = tmp_path / "rep"
    write_report(rep, _small_data(path_names=["a"], path_values=np.array([1.0])))
    assert (rep / MARKER).is_file() and (rep / "selection.png").is_file()
    write_report(rep, _small_data())
    assert not (rep / "selection.png").exists() and (rep / "index.html").is_file()
    # an empty folder is fine
    (tmp_path / "empty").mkdir()
    write_report(tmp_path / "empty", _small_data())


def test_report_marks_what_is_not_determined(tmp_path):
    data = _small_data(selected=[{"name": "C1.A", "value": 0.1, "std": None, "std_note": "not determined: the data cannot see X",
                                  "unit": "relative change"}],
                       after_pairs=[{"test": 1, "model": 1, "f_test_hz": 10.0, "f_model_hz": float("nan"),
                                     "frequency_error_pct": float("nan"), "mac": float("nan"), "shape_error_pct": 1.0}])
    text = write_report(tmp_path / "r", data).read_text()
    assert text.count("not determined") >= 4 and ">nan<" not in text.lower()


def test_outputs_follow_the_umask(tmp_path):
    import os
    import stat

    from jaxupdate.io._atomic import atomic_write_text

    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "out.json", "{}\n")
        write_report(tmp_path / "rep", _small_data())
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "out.json").stat().st_mode) == 0o640
    for f in (tmp_path / "rep").iterdir():
        assert stat.S_IMODE(f.stat().st_mode) == 0o640, f.name
    assert stat.S_IMODE((tmp_path / "rep").stat().st_mode) == 0o750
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
