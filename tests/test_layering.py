"""The package's layering, read from the modules' source: each wing imports only the wings below it.

The wings (subpackages named after what they hold) are ordered from the
bottom up in `WINGS`; a module may import its own wing and the wings below,
never one above, and the import graph has no circles. The public modules
(`FACADES`) only re-export: they stand above every wing, and an import of a
name through one counts as an import of the module that defines it (the
bundled examples import `jaxupdate` as users do). `docs/architecture.md`
has the table.
"""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "jaxupdate"
#: From the bottom up: a wing may import itself and those before it.
WINGS = ("base", "linalg", "model", "data", "modal", "correlation", "updating", "report", "examples", "io",
         "study", "cli")
#: The public modules that only re-export (and the entry point): no wing imports them but through the names
#: they re-export.
FACADES = ("jaxupdate", "jaxupdate.io", "jaxupdate.plots", "jaxupdate.cli", "jaxupdate.__main__")


def _module_names(package: Path) -> dict[str, Path]:
    names = {}
    for path in sorted(package.rglob("*.py")):
        parts = ("jaxupdate", *path.relative_to(package).with_suffix("").parts)
        names[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return names


def _raw_imports(name: str, path: Path, bound: bool = False) -> list[tuple[str, tuple[str, ...]]]:
    """`(module, imported names)` of every import of `path`, relative ones resolved, function-level ones
    included (a lazy import is a dependency too); `bound`: the names as bound (`as` names)."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(alias.name, ()) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:
                module = ".".join(package[: len(package) - node.level + 1] + ([module] if module else []))
            out.append((module, tuple((alias.asname or alias.name) if bound else alias.name for alias in node.names)))
    return out


def import_graph(package: Path = PACKAGE) -> dict[str, set[str]]:
    """Module -> the `jaxupdate` modules it imports; a name taken through a facade is an edge to the module
    that defines it, a submodule imported by name (`from . import _host`) an edge to that submodule."""
    modules = _module_names(package)
    reexports: dict[str, dict[str, str]] = {}
    for facade in FACADES:
        if facade in modules:
            reexports[facade] = {n: m for m, names in _raw_imports(facade, modules[facade], bound=True) for n in names}
    graph = {}
    for name, path in modules.items():
        edges = set()
        for module, names in _raw_imports(name, path):
            if module != "jaxupdate" and not module.startswith("jaxupdate."):
                continue
            subs = [f"{module}.{n}" for n in names if f"{module}.{n}" in modules]
            edges.update(subs)
            if module in reexports and name not in FACADES:
                edges.update(reexports[module].get(n, module) for n in names if f"{module}.{n}" not in modules)
            elif len(subs) < len(names) or not names:
                edges.add(module)
        graph[name] = {e for e in edges if e in modules and e != name}
    return graph


def wing_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in WINGS else None


def layering_offences(package: Path = PACKAGE) -> list[str]:
    """Every import that runs up a wing or into a facade, and every module outside a wing."""
    graph = import_graph(package)
    bad = []
    for module, edges in sorted(graph.items()):
        if module in FACADES:
            continue
        wing = wing_of(module)
        if wing is None:
            bad.append(f"{module}: in no wing")
            continue
        for target in sorted(edges):
            if target in FACADES:
                bad.append(f"{module} imports the facade {target}")
            elif wing_of(target) is not None and WINGS.index(wing_of(target)) > WINGS.index(wing):
                bad.append(f"{module} ({wing}) imports {target} ({wing_of(target)}), a wing above it")
    return bad


def circles(package: Path = PACKAGE) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    graph = {m: e for m, e in import_graph(package).items() if m not in FACADES}
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_resolver_sees_relative_lazy_and_facade_imports():
    # Guard the guard: known imports of each form are seen.
    graph = import_graph()
    assert "jaxupdate.io._load" in graph["jaxupdate.cli._main"]  # a lazy relative import
    assert "jaxupdate.base._errors" in graph["jaxupdate.io._atomic"]
    assert "jaxupdate.linalg._host" in graph["jaxupdate.modal._nelson"]  # `from ..linalg import _host`
    # the examples import `jaxupdate` as users do: the edge is to the module that defines the name
    assert "jaxupdate.model._frame" in graph["jaxupdate.examples.garteur"]
    assert "jaxupdate" not in graph["jaxupdate.examples.garteur"]


def test_every_module_is_in_a_wing_and_imports_only_downward():
    bad = layering_offences()
    assert not bad, "imports against the wings' order:\n" + "\n".join(bad)


def test_the_import_graph_has_no_circles():
    found = circles()
    assert not found, "circular imports:\n" + "\n".join(" <-> ".join(c) for c in found)


def test_a_planted_upward_import_and_a_planted_circle_are_caught(tmp_path):
    copy = tmp_path / "jaxupdate"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    errors = copy / "base" / "_errors.py"
    errors.write_text(errors.read_text(encoding="utf-8") + "\n\ndef _planted():\n    from ..modal import _nelson\n",
                      encoding="utf-8")
    assert any("jaxupdate.base._errors (base) imports jaxupdate.modal._nelson" in b for b in layering_offences(copy))
    assert any("jaxupdate.base._errors" in c and "jaxupdate.modal._nelson" in c for c in circles(copy))
    assert layering_offences() == [] and circles() == []  # the package itself untouched
