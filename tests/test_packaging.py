import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands() -> list[str]:
    blocks = re.findall(r"```bash\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    return [line for block in blocks for line in block.splitlines() if line.startswith("python3 -m venv")]


def test_readme_gives_exactly_two_setup_commands():
    commands = _readme_commands()
    assert len(commands) == 2
    assert commands[0].endswith("swarm-rl train") and commands[1].endswith("python -m pytest")


def test_ci_runs_the_readme_test_command_verbatim():
    assert _readme_commands()[1] in (ROOT / ".ci" / "run").read_text().splitlines()


def test_constraints_pin_the_core_stack():
    pins = dict(
        line.split("==") for line in (ROOT / "constraints.txt").read_text().splitlines()
        if "==" in line and not line.startswith("#")
    )
    assert pins["torch"] == "2.13.0"
    assert pins["torchrl"].startswith("0.15.") and pins["tensordict"].startswith("0.15.")
    for name in ("numpy", "scipy", "matplotlib", "tqdm"):
        assert name in pins


@pytest.mark.parametrize("module", ["swarm_rl.core.sec", "swarm_rl.core.geometry", "swarm_rl.cli"])
def test_every_package_imports_first_in_a_fresh_interpreter(module):
    subprocess.run([sys.executable, "-c", f"import {module}"], check=True)


def test_every_imported_distribution_is_declared():
    import ast
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]

    def names(requirements):
        return {re.split(r"[<>=!~\[ ]", d)[0].lower() for d in requirements}

    core, extras = names(project["dependencies"]), project["optional-dependencies"]
    behind = {"interop": names(extras["vmas"]) | names(extras["pettingzoo"]),  # extras only there
              "ray_backend.py": names(extras["ray"])}
    for path in (ROOT / "swarm_rl").rglob("*.py"):
        imported = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                imported.add(node.module.split(".")[0])
        third_party = imported - set(sys.stdlib_module_names) - {"swarm_rl"}
        allowed = core | behind.get(path.parent.name, set()) | behind.get(path.name, set())
        assert third_party <= allowed, (path, third_party - allowed)


def test_the_ray_extra_and_everything_it_installs_are_pinned():
    pytest.importorskip("ray")
    from importlib.metadata import requires

    pins = {re.split("==", line)[0].lower().replace("_", "-") for line in (ROOT / "constraints.txt").read_text().splitlines()
            if "==" in line}
    assert "ray==2.61.0" in (ROOT / "constraints.txt").read_text().splitlines()
    todo, seen = ["ray"], set()
    while todo:
        name = todo.pop()
        seen.add(name)
        for requirement in requires(name) or []:
            if "extra ==" not in requirement:
                dependency = re.split(r"[<>=!~\[ ;]", requirement)[0].lower().replace("_", "-")
                assert dependency in pins, f"{dependency} (required by {name}) is not pinned in constraints.txt"
                todo += [dependency] if dependency not in seen else []


def test_the_readme_tour_runs_as_written(monkeypatch):
    section = (ROOT / "README.md").read_text().split("## A short tour", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    monkeypatch.chdir(ROOT)  # its checkpoint path is relative to the repository
    namespace = {}
    exec(compile(code, "README.md: A short tour", "exec"), namespace)
    assert namespace["td"]["agents", "observation"].shape == (32, 20, 9)
    assert namespace["episodes"].times.shape == (32,)
