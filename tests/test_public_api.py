"""The notebook, the benchmarks and the bundled examples use only public names.

Read from their source (the notebook's code cells), so a private import cannot
creep back: what they need is exported from `jaxupdate` (in the layers of its
docstring), `jaxupdate.io`, `jaxupdate.plots`, `jaxupdate.cli` or
`jaxupdate.examples`.
"""

from __future__ import annotations

import ast
import importlib
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Instrumentation, not use: the end-to-end benchmark counts calls of the host solvers' classes.
ALLOWED = {"benchmarks/update.py": {"jaxupdate.linalg._host", "jaxupdate.model._sparse"}}


def _sources():
    """(relative path, source) of every caller that must stay on the public API."""
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
        code = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
        # IPython magics are not Python; they import nothing of ours.
        yield path.relative_to(ROOT).as_posix(), "\n".join(l for l in code.splitlines() if not l.lstrip().startswith(("%", "!")))
    for folder in ("notebooks", "benchmarks", "jaxupdate/examples"):
        for path in sorted((ROOT / folder).glob("*.py")):
            yield path.relative_to(ROOT).as_posix(), path.read_text(encoding="utf-8")


def _private(module: str) -> bool:
    return any(part.startswith("_") and not part.startswith("__") for part in module.split(".")[1:])


def _uses(rel: str, source: str):
    """(module, imported names) of each `jaxupdate` import, relative ones resolved, and `jaxupdate._x` attributes."""
    package = rel[: -len(Path(rel).name)].rstrip("/").replace("/", ".")
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, ()
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([module] if module else []))
            yield module, tuple(a.name for a in node.names)
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "jaxupdate":
            yield f"jaxupdate.{node.attr}", ()


def _offences(rel: str, source: str) -> list[str]:
    bad = []
    for module, names in _uses(rel, source):
        if module != "jaxupdate" and not module.startswith("jaxupdate."):
            continue
        used = {module} | {f"{module}.{n}" for n in names if n.startswith("_") and not n.startswith("__")}
        bad += sorted(m for m in used if _private(m) and m not in ALLOWED.get(rel, ()))
    return bad


def test_guard_sees_private_imports():
    # Names as the wings spell them (a private module in a wing) and as a flat package would.
    src = ("import jaxupdate\nfrom jaxupdate.updating._correction import fit_parameters\n"
           "from jaxupdate.report import _plots\nx = jaxupdate._flat\n")
    assert _offences("benchmarks/x.py", src) == ["jaxupdate.updating._correction", "jaxupdate.report._plots",
                                                 "jaxupdate._flat"]
    assert _offences("jaxupdate/examples/x.py", "from ..modal._analysis import modal_analysis\n") == [
        "jaxupdate.modal._analysis"]
    assert _offences("benchmarks/x.py", "from jaxupdate import ModalProblem, __version__\nimport jaxupdate.io\n") == []


def test_callers_use_only_public_names():
    sources = dict(_sources())
    assert "notebooks/paper_study.ipynb" in sources and "benchmarks/coverage.py" in sources
    offenders = [f"{rel}: {', '.join(bad)}" for rel, src in sources.items() if (bad := _offences(rel, src))]
    assert not offenders, "private jaxupdate modules used:\n" + "\n".join(offenders)


def test_the_public_names_they_import_exist():
    # Without running the notebook or the benchmarks: every name they take from a public module is there.
    missing = []
    for rel, src in _sources():
        for module, names in _uses(rel, src):
            if (module == "jaxupdate" or module.startswith("jaxupdate.")) and not _private(module):
                mod = importlib.import_module(module)
                missing += [f"{rel}: {module}.{n}" for n in names if not hasattr(mod, n) and not _is_module(module, n)]
    assert not missing, "\n".join(missing)


def _is_module(package: str, name: str) -> bool:
    try:
        importlib.import_module(f"{package}.{name}")
    except ModuleNotFoundError:
        return False
    return True
