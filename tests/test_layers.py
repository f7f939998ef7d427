"""The house: imports point down the layers of DESIGN.md, there are no import cycles, and every DVC stage's deps
cover the library code it runs.

Layers (DESIGN.md "Rules of the house"): (types, frames, answer) -> config -> (world, data, metrics) -> rewards ->
policy -> (training, evaluation) -> cli. A package imports itself and the layers before it, never a package of
its own layer. Decided where DESIGN.md is silent (docs/architecture.md): ``boxes`` (box geometry), ``atomic``
(atomic writes), ``openai_client`` (the HTTP client of OpenAI-compatible servers) and ``progress`` (progress bars)
sit in the bottom layer;
``answer`` may name ``types.Sample`` (the renderer's argument); ``tracking`` and ``profiles`` (both only read
config) sit beside world, data and metrics; ``registry`` (the model registry) sits there too, on ``tracking``'s store.

Every import counts, also the ones inside functions: a lazy import is still a dependency.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "autodrive_p3"

BOTTOM = {"types", "frames", "boxes", "atomic", "openai_client", "progress"}
CONFIG = BOTTOM | {"answer", "config"}
MIDDLE = CONFIG | {"world", "data", "metrics", "tracking", "profiles", "registry"}

# package -> the packages it may import (besides itself)
MAY_IMPORT: dict[str, set[str]] = {
    "types": set(),
    "frames": set(),
    "boxes": set(),
    "atomic": set(),
    "openai_client": set(),
    "progress": set(),
    "answer": {"types"},  # the renderer's argument type
    "config": BOTTOM | {"answer"},
    "world": CONFIG,
    "data": CONFIG,
    "metrics": CONFIG,
    "tracking": CONFIG,
    "profiles": CONFIG,
    "registry": CONFIG | {"tracking"},  # the model registry sits on the tracking store (docs/architecture.md)
    "launch": CONFIG,  # starts a training stage: params.yaml's launch section only
    "rewards": MIDDLE,
    "policy": MIDDLE | {"rewards"},
    "training": MIDDLE | {"rewards", "policy"},
    "evaluation": MIDDLE | {"rewards", "policy"},
    "cli": MIDDLE | {"rewards", "policy", "training", "evaluation"},
}


def module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


MODULES = {module_name(p): p for p in sorted(SRC.rglob("*.py"))}


def imported(name: str) -> set[str]:
    """The autodrive_p3 modules ``name`` imports (anywhere in the file), resolved to modules that exist."""
    path = MODULES[name]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            targets = [f"{base}.{a.name}" for a in node.names] + [base]
        for t in targets:
            if t.split(".")[0] != "autodrive_p3":
                continue
            while t and t not in MODULES:  # `from pkg import name` names an attribute, not a module
                t = t.rpartition(".")[0]
            if t and t != "autodrive_p3":
                out.add(t)
    return out


def package_of(module: str) -> str:
    return module.split(".")[1]


def test_the_table_names_every_package():
    packages = {package_of(m) for m in MODULES if m != "autodrive_p3"}
    assert packages == set(MAY_IMPORT), "a package is missing from (or stale in) the layer table"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m != "autodrive_p3"))
def test_imports_point_down(module):
    pkg = package_of(module)
    bad = sorted(t for t in imported(module) if package_of(t) != pkg and package_of(t) not in MAY_IMPORT[pkg])
    assert not bad, f"{module} ({pkg}) imports {bad}; {pkg} may import only {sorted(MAY_IMPORT[pkg])}"


def test_no_import_cycles():
    graph = {m: imported(m) - {m} for m in MODULES}
    state: dict[str, int] = {}  # 1 = on the current path, 2 = done

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycle = path[path.index(n) :] + [n] if n in path else [m, n]
                raise AssertionError(f"import cycle: {' -> '.join(cycle)}")
            if n not in state:
                visit(n, [*path, n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


def test_table_follows_the_layers():
    # the table is the layer order: a package may import a lower one, never the other way round
    for pkg, allowed in MAY_IMPORT.items():
        for other in allowed:
            assert pkg not in MAY_IMPORT[other], f"{pkg} and {other} may import each other"


# --- dvc.yaml deps cover what each stage imports --------------------------------------------------------------


def closure(roots: set[str]) -> set[str]:
    """The modules ``roots`` load, transitively, with every enclosing package's ``__init__``."""
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        parts = m.split(".")
        todo += [".".join(parts[:k]) for k in range(2, len(parts))]  # parent packages run first
        todo += imported(m)
    return seen


def stage_imports(stage_file: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(stage_file.read_text())):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
        if isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        for n in names:
            while n and n not in MODULES:
                n = n.rpartition(".")[0]
            if n:
                roots.add(n)
    return roots


def is_empty_package(path: Path) -> bool:
    """An ``__init__`` with no imports, functions or classes (a docstring, a version) changes no stage output."""
    body = ast.parse(path.read_text()).body
    code = (ast.Import, ast.ImportFrom, ast.FunctionDef, ast.ClassDef)
    return path.name == "__init__.py" and not any(isinstance(n, code) for n in body)


def dvc_stages() -> list[tuple[str, dict]]:
    out = []
    for name in ("dvc.yaml", "ablations/dvc.yaml"):
        for stage, body in yaml.safe_load((ROOT / name).read_text())["stages"].items():
            out.append((f"{name}:{stage}", body.get("do", body)))
    return out


def test_dvc_yaml_files_exist():
    assert (ROOT / "dvc.yaml").is_file() and (ROOT / "ablations" / "dvc.yaml").is_file()
    assert {s for s, _ in dvc_stages()} >= {
        f"dvc.yaml:{n}" for n in ("world", "build_data", "sft", "grpo", "evaluate")
    }


@pytest.mark.parametrize(("stage", "body"), dvc_stages(), ids=[s for s, _ in dvc_stages()])
def test_stage_deps_cover_its_library_code(stage, body):
    # python -m stages.<name>, or python -m autodrive_p3.launch stages.<name> (the launcher's code runs too)
    launched = re.search(r"python -m (autodrive_p3\.launch )?(stages\.\w+)", body["cmd"])
    stage_file = ROOT / (launched.group(2).replace(".", "/") + ".py")
    roots = stage_imports(stage_file) | ({"autodrive_p3.launch"} if launched.group(1) else set())
    deps = [d.rstrip("/") for d in body.get("deps", []) if isinstance(d, str) and d.startswith("src/")]
    needed = sorted(
        MODULES[m].relative_to(ROOT).as_posix() for m in closure(roots) if not is_empty_package(MODULES[m])
    )
    missing = [f for f in needed if not any(f == d or f.startswith(d + "/") for d in deps)]
    assert not missing, f"{stage}: deps miss library files the stage runs: {missing}"
