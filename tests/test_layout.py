"""The layers of docs/layout.md, checked on the imports of every module (at the top of a file or inside a function):
arrows point one way."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


def module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """The project modules a file imports (``sb3_intsac...`` and ``benchmarks...``), wherever the import sits."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module)
            found |= {f"{node.module}.{alias.name}" for alias in node.names}  # from benchmarks import report
        elif isinstance(node, ast.ImportFrom) and node.level:  # relative: resolve against the file's package
            package = module_name(path).split(".")
            if path.name != "__init__.py":
                package = package[:-1]
            base = ".".join(package[: len(package) - node.level + 1])
            found.add(f"{base}.{node.module}" if node.module else base)
    return {name for name in found if name.split(".")[0] in ("sb3_intsac", "benchmarks")}


def modules(folder: str) -> dict[str, set[str]]:
    return {module_name(path): imports(path) for path in sorted((REPO / folder).rglob("*.py"))}


CLI = {
    "benchmarks.compare",
    "benchmarks.report",
    "benchmarks.variants",
    "benchmarks.tune",
    "benchmarks.publish",
    "benchmarks.summary",
    "benchmarks.aggregate",
}


def test_the_library_never_imports_the_benchmarks():
    offenders = {name: sorted(i for i in found if i.startswith("benchmarks")) for name, found in modules("sb3_intsac").items()}
    assert not {name: found for name, found in offenders.items() if found}


# the algorithms and what builds or launches them; the envs may use the rest (the spaces' mask layout, the cache)
ALGORITHM_MODULES = (
    "intsac",
    "tqc",
    "crossq",
    "common",
    "policies",
    "mixed",
    "critics",
    "distributions",
    "buffers",
    "family",
    "samplers",
    "zoo",
    "train",
    "enjoy",
    "export",
    "stopping",
)


def test_the_envs_know_nothing_of_the_algorithms():
    offenders = {
        name: sorted(i for i in found if i.split(".")[1:2] and i.split(".")[1] in ALGORITHM_MODULES)
        for name, found in modules("sb3_intsac").items()
        if name.startswith("sb3_intsac.envs")
    }
    assert offenders and not {name: found for name, found in offenders.items() if found}


@pytest.mark.parametrize("layer", ["benchmarks.runner", "benchmarks.probes"])
def test_runner_and_probes_import_only_the_runner_and_the_library(layer):
    """The probes import the runner, never each other or the command-line tools; the runner none of them."""
    found = {name: imports_ for name, imports_ in modules("benchmarks").items() if name.startswith(layer)}
    assert found, layer
    offenders = {
        name: sorted(
            i for i in imports_ if i.startswith("benchmarks") and i != "benchmarks" and not i.startswith("benchmarks.runner")
        )
        for name, imports_ in found.items()
    }
    assert not {name: bad for name, bad in offenders.items() if bad}


def test_the_benchmark_folder_holds_only_the_tools_the_runner_and_the_probes():
    top = {module_name(path) for path in (REPO / "benchmarks").glob("*.py")} - {"benchmarks"}
    assert top == CLI, "a new module at the top of benchmarks/: a command-line tool (add it here), or runner/probes"


def test_the_launcher_package_imports_in_one_direction():
    """sb3_intsac/zoo/: registry, then entries (the YAML checks), then manager, then cli; each imports only those
    before it (its package docstring says so)."""
    order = ["registry", "entries", "manager", "cli"]
    found = {name.rsplit(".", 1)[1]: imports_ for name, imports_ in modules("sb3_intsac/zoo").items() if name.count(".") == 2}
    assert sorted(found) == sorted(order)
    for position, name in enumerate(order):
        inside = {i.split(".")[2] for i in found[name] if i.startswith("sb3_intsac.zoo.")}
        assert inside <= set(order[:position]), (name, inside)
