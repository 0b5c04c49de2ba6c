"""The package's layout: stages in the order the data flows, imports pointing one way.

The import graph is read from the source (every `import` and `from ... import`, inside
functions too), so that a lazy import cannot hide a cycle or an upward dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "drlurban"
#: The stages, in the order the data flows; a module may import its own stage and earlier ones.
STAGES = ("sim", "task", "perception", "vae", "agents", "experiments")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def imports_of(path: Path, name: str, known: set[str]) -> set[str]:
    """The drlurban modules that the file imports (a `from package import module` counts as
    the module; `from module import name` as the module)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names]
        else:
            continue
        found.update(t for t in targets if t == "drlurban" or t.startswith("drlurban."))
    return found


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {name: imports_of(path, name, known) for name, path in mods.items()}


def stage_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in STAGES else None


def test_every_module_belongs_to_a_stage():
    loose = [m for m in modules() if stage_of(m) is None and m not in ("drlurban", "drlurban.__main__")]
    assert loose == [], f"modules outside the stages {STAGES}: {loose}"


def test_imports_point_down_the_pipeline():
    upward = []
    for module, targets in graph().items():
        stage = stage_of(module)
        if stage is None:
            continue
        for target in targets:
            target_stage = stage_of(target)
            if target == "drlurban":
                continue  # the root's attributes (__version__): it imports only the task registry, no cycle
            if target_stage is None:
                upward.append(f"{module} imports {target} (the package's command line)")
            elif STAGES.index(target_stage) > STAGES.index(stage):
                upward.append(f"{module} ({stage}) imports {target} ({target_stage})")
    assert upward == []


def test_the_package_root_imports_only_the_task_registry_and_numpys_switch():
    """drlurban/__init__.py switches numpy's AVX-512 loops off before anything imports numpy
    (drlurban.sim.numpy_loops, which imports nothing but os and sys), registers the env and
    names the observation types by entry point; importing the package must not pull in the
    later stages (torch, the agents)."""
    assert graph()["drlurban"] <= {"drlurban.sim", "drlurban.sim.numpy_loops", "drlurban.task",
                                   "drlurban.task.observations", "drlurban.task.vocabulary"}


def test_no_import_cycle():
    edges = graph()
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(path[path.index(nxt):] + [nxt] if nxt in path else [node, nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for start in sorted(edges):
        if start not in state:
            visit(start, [start])
    assert cycles == []


@pytest.mark.parametrize("source, expected", [
    ("from drlurban.sim import scene\n", {"drlurban.sim.scene"}),
    ("def f():\n    from drlurban.experiments.plots import success_bars\n", {"drlurban.experiments.plots"}),
    ("import drlurban.task.env as e\n", {"drlurban.task.env"}),
])
def test_the_graph_sees_every_kind_of_import(tmp_path, source, expected):
    path = tmp_path / "probe.py"
    path.write_text(source)
    assert imports_of(path, "drlurban.agents.probe", set(modules())) == expected
