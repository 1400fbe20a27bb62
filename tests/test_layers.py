"""The package's layers import downwards only: the graph of imports between the top-level
parts of ``swarm_rl`` (subpackages and modules), read from the source, has no cycle."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "swarm_rl"


def _part(module: str) -> str | None:
    """``swarm_rl.envs.starts`` -> ``envs``; ``swarm_rl`` itself -> None."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def import_graph(package: Path = PACKAGE) -> dict[str, set[str]]:
    """part -> the other parts it imports (at any depth of the file, lazy imports included)."""
    graph = defaultdict(set)
    for path in package.rglob("*.py"):
        parts = path.relative_to(package.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        source = parts[1] if len(parts) > 1 else None
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = ([node.module] if node.module != "swarm_rl"
                         else [f"swarm_rl.{alias.name}" for alias in node.names])
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                continue
            for name in names:
                if name.split(".")[0] == "swarm_rl" and (target := _part(name)) and target != source:
                    graph[source].add(target)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a path ``[a, b, ..., a]``, or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt] if nxt in path else [node, nxt]
            if nxt not in state and (cycle := visit(nxt, path + [nxt])):
                return cycle
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start, [start])):
            return cycle
    return None


def test_the_import_graph_has_no_cycle():
    graph = import_graph()
    assert {"core", "envs", "experts", "modules", "io", "tasks", "trainers", "evaluation"} <= set(graph) | {"core"}
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle between swarm_rl parts: " + " -> ".join(cycle)


def test_the_layers_sit_where_they_should():
    graph = import_graph()
    assert not graph.get("core"), f"swarm_rl.core imports {sorted(graph['core'])}: it must import nothing of swarm_rl"
    assert graph["experts"] <= {"core", "keys"}
    assert graph["tasks"] <= {"core", "envs", "experts", "deploy", "keys"}, "the task records sit on envs and experts"
    assert graph["deploy"] <= {"core", "experts", "keys"}, "the wrappers a robot runs sit on the maths and the laws"
    assert "deploy" in graph["evaluation"] and "deploy" in graph["export"], "evaluation and export use the wrappers"
    for low in ("envs", "experts", "modules", "core", "io"):
        assert "tasks" not in graph.get(low, set()), f"{low} imports the task registry, which sits above it"
    for low in ("envs", "experts", "modules", "core", "io", "deploy"):
        assert not graph.get(low, set()) & {"trainers", "evaluation", "reproduce", "cli", "sweep"}, low
    assert "io" in graph["evaluation"] and "trainers" not in graph["evaluation"]


def test_the_cycle_finder_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_task_reads_the_graph_layout():
    """SwarmEnv owns the layout: a task's env and laws work on whatever graph it is handed."""
    task_files = list((PACKAGE / "tasks").rglob("*.py"))
    readers = [f"{path.relative_to(PACKAGE.parent)}:{number}" for path in task_files
               for number, line in enumerate(path.read_text().splitlines(), 1)
               if ".sparse" in line or "neighbours=" in line]
    assert not readers, f"task code reads the layout option: {readers}"


def test_the_top_level_names_are_the_objects_of_their_homes():
    import importlib

    import swarm_rl

    for name in swarm_rl.__all__:
        home = importlib.import_module(swarm_rl._HOMES[name])
        assert getattr(swarm_rl, name) is getattr(home, name), name
    assert "make_env" in dir(swarm_rl)
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        swarm_rl.nothing_here  # noqa: B018
