"""The package's layering, read from the modules' source: data flow runs one way.

The numerical core never imports the file layer (`jaxupdate.io`): readers build
core types, the command line wires readers to the core. A test keeps it so.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "jaxupdate"
#: Modules allowed to import the file layer: the layer itself and the applications that wire it to
#: the core: the command line and the study runner.
IO_USERS = ("io/", "_cli.py", "study/")


def _imports(path: Path) -> set[str]:
    """Absolute names of the `jaxupdate` modules that `path` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = ["jaxupdate", *path.relative_to(PACKAGE).parent.parts]
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names.add(module)
            names.update(f"{module}.{alias.name}" for alias in node.names)
    return {n for n in names if n == "jaxupdate" or n.startswith("jaxupdate.")}


def _modules():
    return sorted(p for p in PACKAGE.rglob("*.py"))


def test_resolver_sees_relative_imports():
    # Guard the guard: a module known to import the file layer is seen doing so.
    assert any(n.startswith("jaxupdate.io") for n in _imports(PACKAGE / "_cli.py"))
    assert "jaxupdate.base._errors" in _imports(PACKAGE / "io" / "_atomic.py")


def test_no_numerical_module_imports_the_file_layer():
    offenders = []
    for path in _modules():
        rel = path.relative_to(PACKAGE).as_posix()
        if rel.startswith(IO_USERS):
            continue
        bad = sorted(n for n in _imports(path) if n == "jaxupdate.io" or n.startswith("jaxupdate.io."))
        if bad:
            offenders.append(f"{rel}: {', '.join(bad)}")
    assert not offenders, "the core imports the file layer:\n" + "\n".join(offenders)
