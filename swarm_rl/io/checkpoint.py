"""Checkpoints: written atomically, read without running anything, bounded in size.

A training checkpoint holds everything needed to resume exactly (network, optimizer, RNG
states, the packed replay buffer of :mod:`swarm_rl.trainers.replay`, iteration, the number
of collection workers); a policy
file (``export_policy``) only what acting needs. Both are ``torch.save`` files of plain
containers (dict, list, str, int, float, bool, None) and tensors, so :func:`load` reads
them with ``torch.load(weights_only=True)``: a file whose pickle asks for anything else (a
function to call, a class to build) is refused before any of it runs. Every problem with a
file (missing, truncated, not a checkpoint, from a newer swarm-rl, a field of the wrong
type) is a one-line ``ValueError`` naming the file.
"""

from __future__ import annotations

import os
import platform
import re
import tempfile
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import torch

from swarm_rl import numerics
from swarm_rl.core.records import BinGeometry
from swarm_rl.modules.policy import DistributedPolicyNet

FORMAT = "swarm-rl/2"  # 2: the replay buffer is packed (replay.py); 1: every step's messages
READABLE = ("swarm-rl/1", FORMAT)  # policy files of format 1 load unchanged
POLICY_FIELDS = ("task", "net", "env_params", "state_dict")

_dict, _optional_dict = (dict,), (dict, type(None))
FIELD_TYPES = {  # the type of every field a checkpoint may hold
    "format": (str,), "task": (str,), "net": _dict, "env_params": _dict, "state_dict": _dict,
    "config": _optional_dict, "versions": _dict, "numerics": _dict, "iteration": (int,),
    "metrics": _dict, "optimizer": _dict, "beta": (float, int), "rng": _dict, "buffer": _optional_dict,
    "critic": _dict, "workers": (int,),
}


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


def _unreadable(error: Exception) -> str:
    """Why ``torch.load(weights_only=True)`` refused a file, in one line."""
    text = str(error)
    asked = re.search(r"GLOBAL ([\w.]+)", text)
    if asked:
        return f"its pickle asks for {asked.group(1)}, which no checkpoint holds (refused; nothing of it ran)"
    first = next((line.strip() for line in text.splitlines() if line.strip()), "")
    return f"torch.load cannot read it ({type(error).__name__}: {first[:120]}); truncated, or not a torch file"


def load(path: str | Path, *, require: tuple[str, ...] = ()) -> dict:
    """The checkpoint in ``path`` (loaded on the CPU), checked field by field.

    ``require``: fields that must be present (``POLICY_FIELDS`` for a policy).
    """
    path = Path(path)
    name = repr(str(path))
    if not path.is_file():
        raise ValueError(f"checkpoint {name} {'is a folder, not a file' if path.is_dir() else 'does not exist'}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except PermissionError:
        raise ValueError(f"checkpoint {name} cannot be read (permission denied)") from None
    except Exception as error:  # noqa: BLE001 - torch raises many types for a bad file; all mean the same
        raise ValueError(f"{name} is not a swarm-rl checkpoint: {_unreadable(error)}") from None
    if not isinstance(payload, dict) or not isinstance(payload.get("format"), str) \
            or not payload["format"].startswith("swarm-rl/"):
        raise ValueError(f"{name} is not a swarm-rl checkpoint (no 'format' field naming swarm-rl)")
    if payload["format"] not in READABLE:
        number = payload["format"].removeprefix("swarm-rl/")
        newer = number.isdigit() and int(number) > int(FORMAT.removeprefix("swarm-rl/"))
        raise ValueError(f"{name} has format {payload['format']!r}"
                         + (", written by a newer swarm-rl (upgrade to read it)" if newer else ", which no swarm-rl wrote")
                         + f"; this version reads {', '.join(READABLE)}")
    for field, value in payload.items():
        types = FIELD_TYPES.get(field)
        if types is not None and not isinstance(value, types):
            raise ValueError(f"{name}: field {field!r} must be {' or '.join(t.__name__ for t in types)}, "
                             f"got {type(value).__name__}")
    state_dict = payload.get("state_dict", {})
    bad = next((k for k, v in state_dict.items() if not (isinstance(k, str) and isinstance(v, torch.Tensor))), None)
    if bad is not None:
        raise ValueError(f"{name}: field 'state_dict' must map parameter names to tensors, "
                         f"got {type(state_dict[bad]).__name__} for {bad!r}")
    missing = [field for field in require if field not in payload]
    if missing:
        raise ValueError(f"{name} holds no learned policy (missing {', '.join(missing)})")
    return payload


def env_params(env) -> dict:
    """What a policy needs of the env it runs in, as a checkpoint stores it: the bin geometry
    and, where the observation has further blocks, their names (``observe``)."""
    observe = list(getattr(env, "observe", ()))
    return {**env.geometry.as_dict(), **({"observe": observe} if observe else {})}


def observed_blocks(payload: dict) -> list[str]:
    """The further observation blocks a checkpoint's policy reads (``[]``: the task's own)."""
    observe = payload["env_params"].get("observe", [])
    if not (isinstance(observe, list) and all(isinstance(name, str) for name in observe)):
        raise ValueError(f"checkpoint field env_params.observe must be a list of block names, got {observe!r}")
    return observe


def policy_payload(*, task: str, net: DistributedPolicyNet, env_params: dict, config: dict | None) -> dict:
    return {
        "format": FORMAT,
        "task": task,
        "net": net.config(),
        "env_params": env_params,
        "state_dict": {k: v.detach().to("cpu", copy=True) for k, v in net.state_dict().items()},  # any device's net
        "config": config,
        "versions": library_versions(),
        "numerics": numerics.describe(),
    }


POLICY_FILE_FIELDS = ("format", "task", "net", "env_params", "state_dict", "config", "versions", "numerics",
                      "iteration", "metrics")


def export_policy(checkpoint: dict, path: str | Path) -> Path:
    """A small policy file (no optimizer, buffer or RNG state) from a training checkpoint."""
    return save_atomic({k: checkpoint[k] for k in POLICY_FILE_FIELDS if k in checkpoint}, path)


def check_compatible(payload: dict, *, task: str, num_bins: int, obs_dim: int, comm_size: int | None = None,
                     geometry: BinGeometry | None = None) -> None:
    """Raise a ValueError naming the first mismatch between a checkpoint and its use; with
    ``geometry``, also a bin geometry other than the one the policy was trained on (the
    same bin counts would mean other things)."""
    net = payload["net"]
    expected = {"task": task, "num_bins": num_bins, "obs_dim": obs_dim}
    if comm_size is not None:
        expected["comm_size"] = comm_size
    found = {"task": payload["task"], **{k: net.get(k) for k in expected if k != "task"}}
    for name, value in expected.items():
        if found[name] != value:
            raise ValueError(f"checkpoint was made for {name}={found[name]!r}, but {name}={value!r} is needed")
    if geometry is not None:
        trained = BinGeometry.from_mapping(payload["env_params"], source="checkpoint env_params")
        if trained != geometry:
            raise ValueError(f"checkpoint was trained with {trained}, but the env has {geometry}")


def check_resumable(state: dict, net: DistributedPolicyNet, *, task: str, num_bins: int, obs_dim: int) -> None:
    """A ValueError naming every field in which the run's network differs from the checkpoint's
    (or a training checkpoint of an older format, whose buffer this version cannot read)."""
    if state["format"] != FORMAT:
        raise ValueError(f"cannot resume a {state['format']} training checkpoint (its replay buffer predates "
                         f"{FORMAT}); its policy still loads, but the run must start anew")
    check_compatible(state, task=task, num_bins=num_bins, obs_dim=obs_dim, comm_size=net.comm_size)
    differing = {k: (v, state["net"].get(k)) for k, v in net.config().items() if state["net"].get(k) != v}
    if differing:
        raise ValueError(f"cannot resume: the config's network differs from the checkpoint's "
                         f"(field: (config, checkpoint)) {differing}")


def rng_state(env) -> dict:
    """The random state a run needs to continue exactly: the env's generator and torch's
    (with the env on a GPU, also that GPU's default generator: the actions are sampled there)."""
    state = {"env": env.rng.get_state(), "torch": torch.get_rng_state()}
    if env.device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(env.device)
    return state


def restore_rng(state: dict, env) -> None:
    env.rng.set_state(state["rng"]["env"])
    torch.set_rng_state(state["rng"]["torch"])
    if env.device.type == "cuda" and "cuda" in state["rng"]:
        torch.cuda.set_rng_state(state["rng"]["cuda"], env.device)


def build_net(payload: dict) -> DistributedPolicyNet:
    """The policy network of a checkpoint; a ValueError when ``net`` and ``state_dict`` do not
    describe one network."""
    try:
        net = DistributedPolicyNet(**payload["net"])
    except (TypeError, ValueError) as error:
        raise ValueError(f"checkpoint field 'net' does not describe a network: {error}") from None
    try:
        net.load_state_dict(payload["state_dict"])
    except RuntimeError as error:
        detail = " ".join(line.strip() for line in str(error).splitlines()[1:3])
        raise ValueError(f"checkpoint fields 'net' and 'state_dict' disagree: {detail}") from None
    return net.eval()
