"""Checkpoints: written atomically, carrying the config and the library versions.

A training checkpoint holds everything needed to resume exactly (network, optimizer, RNG
states, replay buffer, iteration); a policy file (``export_policy``) only what acting
needs. Either loads with :func:`load_learned_policy`.
"""

from __future__ import annotations

import os
import pickle
import platform
import tempfile
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import torch

from swarm_rl.modules.policy import DistributedPolicyNet

FORMAT = "swarm-rl/1"


def library_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in ("swarm-rl", "torch", "torchrl", "tensordict", "numpy"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "unknown"
    return out


def save_atomic(payload: dict, path: str | Path) -> Path:
    """``torch.save`` to a temporary file in the same folder, then an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"checkpoint {str(path)!r} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except (pickle.UnpicklingError, RuntimeError, EOFError, UnicodeDecodeError, AttributeError):
        raise ValueError(f"{str(path)!r} is not a swarm-rl checkpoint (torch.load cannot read it)") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(f"{str(path)!r} is not a swarm-rl checkpoint")
    return payload


def policy_payload(*, task: str, net: DistributedPolicyNet, env_params: dict, config: dict | None) -> dict:
    return {
        "format": FORMAT,
        "task": task,
        "net": net.config(),
        "env_params": env_params,
        "state_dict": {k: v.detach().clone() for k, v in net.state_dict().items()},
        "config": config,
        "versions": library_versions(),
    }


def export_policy(checkpoint: dict, path: str | Path) -> Path:
    """A small policy file (no optimizer, buffer or RNG state) from a training checkpoint."""
    keep = ("format", "task", "net", "env_params", "state_dict", "config", "versions", "iteration", "metrics")
    return save_atomic({k: checkpoint[k] for k in keep if k in checkpoint}, path)


def check_compatible(payload: dict, *, task: str, num_bins: int, obs_dim: int, comm_size: int | None = None) -> None:
    """Raise a ValueError naming the first mismatch between a checkpoint and its use."""
    net = payload["net"]
    expected = {"task": task, "num_bins": num_bins, "obs_dim": obs_dim}
    if comm_size is not None:
        expected["comm_size"] = comm_size
    found = {"task": payload["task"], **{k: net[k] for k in expected if k != "task"}}
    for name, value in expected.items():
        if found[name] != value:
            raise ValueError(f"checkpoint was made for {name}={found[name]!r}, but {name}={value!r} is needed")


def check_resumable(state: dict, net: DistributedPolicyNet, *, task: str, num_bins: int, obs_dim: int) -> None:
    """A ValueError naming every field in which the run's network differs from the checkpoint's."""
    check_compatible(state, task=task, num_bins=num_bins, obs_dim=obs_dim, comm_size=net.comm_size)
    differing = {k: (v, state["net"][k]) for k, v in net.config().items() if state["net"][k] != v}
    if differing:
        raise ValueError(f"cannot resume: the config's network differs from the checkpoint's "
                         f"(field: (config, checkpoint)) {differing}")


def rng_state(env) -> dict:
    """The random state a run needs to continue exactly: the env's generator and torch's."""
    return {"env": env.rng.get_state(), "torch": torch.get_rng_state()}


def restore_rng(state: dict, env) -> None:
    env.rng.set_state(state["rng"]["env"])
    torch.set_rng_state(state["rng"]["torch"])


def build_net(payload: dict) -> DistributedPolicyNet:
    net = DistributedPolicyNet(**payload["net"])
    net.load_state_dict(payload["state_dict"])
    return net.eval()
