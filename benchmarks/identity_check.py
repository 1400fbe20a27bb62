"""Fingerprints of the package's outputs, to check that a refactor changed none of them.

Run it once with each version of the code on the same machine and compare the two JSON
files (every entry must be equal):

    PYTHONPATH=<old checkout> python benchmarks/identity_check.py --out old.json
    PYTHONPATH=<new checkout> python benchmarks/identity_check.py --out new.json
    python benchmarks/identity_check.py --compare old.json new.json

Fingerprints (SHA-256 of the tensors' bytes): seeded rollouts of every task's env under
random actions on both graph layouts (observations, graphs, labels, rewards, states) and
the ``ExpertLabels`` transform's labels of the same states,
training runs of a few batches (DAgger and PPO) per task, and the shipped checkpoints'
evaluation tables. The command line of the package is called as a user would.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
TASKS = ("rendezvous", "particle_assignment")  # the tasks that both versions have


def _digest(td) -> str:
    h = hashlib.sha256()
    for key in sorted(td.keys(True, True), key=str):
        h.update(str(key).encode())
        h.update(td.get(key).contiguous().cpu().numpy().tobytes())
    return h.hexdigest()[:16]


def rollouts() -> dict:
    try:
        from swarm_rl.tasks import make_env
    except ImportError:  # the version before the task registry
        from swarm_rl.envs import make_env
    from swarm_rl.transforms import ExpertLabels

    out = {}
    for task in TASKS:
        for layout in ("dense", "sparse"):
            env = make_env(task, num_agents=7, batch_size=[3], seed=0, neighbours=layout, horizon=15)
            labels = ExpertLabels(task=task)
            g = torch.Generator().manual_seed(1)
            td = env.reset()
            steps = []
            for _ in range(30):
                td["agents", "action"] = torch.randint(env.num_bins, (3, 7), generator=g)
                td = env.step(td)
                steps.append(_digest(td["next"]))
                if layout == "dense":  # the transform's (cold) labels of the same states
                    steps.append(_digest(labels._call(td["next"].clone()).select(("agents", "expert_action"))))
                td = env.step_mdp(td)
                if td["done"].any():
                    td = env.reset(td)
            out[f"rollout/{task}/{layout}"] = hashlib.sha256("".join(steps).encode()).hexdigest()[:16]
    return out


def _weights(path: Path) -> str:
    from swarm_rl.io.checkpoint import load

    state = load(path)["state_dict"]
    h = hashlib.sha256()
    for name in sorted(state):
        h.update(name.encode())
        h.update(state[name].contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def _cli(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "swarm_rl.cli", *args], check=True, capture_output=True, text=True)


def trainings(work: Path) -> dict:
    out = {}
    for task in TASKS:
        run = work / f"dagger_{task}"
        _cli("train", f"task={task}", "train.iterations=3", "eval.interval=0", "eval.final_agents=[5]",
             "eval.final_trials=2", "eval.workers=1", "eval.shield=false", f"logger.out_dir={run}",
             "logger.backend=none", "--no-progress")
        out[f"dagger/{task}"] = _weights(run / "policy.pt")
        tune = work / f"ppo_{task}"
        _cli("train", f"task={task}", "stage=finetune", "init=none", "train.iterations=2", "eval.interval=0",
             "eval.final_agents=[5]", "eval.final_trials=2", "eval.workers=1", f"logger.out_dir={tune}",
             "logger.backend=none", "--no-progress")
        out[f"ppo/{task}"] = _weights(tune / "policy.pt")
    return out


def tables(work: Path) -> dict:
    out = {}
    for task, policies, agents in (("rendezvous", "centralized,circumcenter,checkpoints/rendezvous_n25.pt", "10,20"),
                                   ("particle_assignment", "centralized,checkpoints/particle_assignment_n25.pt", "5,10")):
        folder = work / f"eval_{task}"
        _cli("evaluate", "--task", task, "--policies", policies, "--agents", agents, "--trials", "8",
             "--out", str(folder), "--workers", "1", "--no-progress")
        rows = json.loads((folder / "results.json").read_text())
        out[f"evaluate/{task}"] = hashlib.sha256(json.dumps(rows, sort_keys=True).encode()).hexdigest()[:16]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path)
    parser.add_argument("--compare", nargs=2, type=Path, metavar=("OLD", "NEW"))
    args = parser.parse_args()
    if args.compare:
        old, new = (json.loads(p.read_text()) for p in args.compare)
        differ = sorted(k for k in old if old[k] != new.get(k))
        for key in sorted(old):
            print(f"{key:40s} {'same' if key not in differ else 'DIFFERENT'}")
        sys.exit(1 if differ else 0)
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        prints = {**rollouts(), **trainings(Path(folder)), **tables(Path(folder))}
    (args.out or Path("identity.json")).write_text(json.dumps(prints, indent=2) + "\n")
    print(json.dumps(prints, indent=2))


if __name__ == "__main__":
    main()
