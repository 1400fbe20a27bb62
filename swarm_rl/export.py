"""Export one agent's network for a robot: a program file and a JSON file of what it needs.

The program is the single-agent function of a learned policy,

    (observation [obs_dim], inflow [*inflow_shape]) -> (probs [P], outflow [P, n]),

saved with ``torch.export`` (``.pt2``, load with ``torch.export.load(path).module()``),
TorchScript (``.pt``, ``torch.jit.load``) or, when the ``onnx`` package is installed, ONNX
(``.onnx``). Next to it, ``<program>.json`` holds the metadata a robot needs to build the
inputs and use the outputs: the task, ``P``, ``n``, the aggregation of the inflow, the
binning geometry (``d_lim``, ``r_in``, ``num_sectors``) and the action centres.

The connectivity shield (:class:`~swarm_rl.deploy.AgentShield`) is written beside the
program as ``<stem>.shield<suffix>`` in the same format,

    (scores [P], velocity [2], offsets [D, 2], velocities [D, 2], seen [D]) -> action [],

from the policy's probabilities, the robot's own velocity and the relative positions and
velocities of the ``D`` neighbours it sees (``D`` may change from step to step; ``seen``
marks padding rows ``False``): the action the shielded TorchRL actor takes. The metadata
names it under ``"shield"``. ``examples/onboard_agent.py`` runs one robot from these files
alone.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import warnings
from pathlib import Path

import torch
from torch import nn

from swarm_rl.core.records import BinGeometry
from swarm_rl.deploy import AgentShield
from swarm_rl.tasks import get_task, make_env
from swarm_rl.modules.policy import DistributedPolicyNet
from swarm_rl.io import checkpoint as ckpt

FORMAT = "swarm-rl-agent/1"
SUFFIXES = {"export": ".pt2", "torchscript": ".pt", "onnx": ".onnx"}
SHIELD_INPUTS = ("scores", "velocity", "offsets", "velocities", "seen")

class AgentNet(nn.Module):
    """One agent's step of a :class:`DistributedPolicyNet`, with probabilities out.

    observation [obs_dim], inflow [*inflow_shape] -> probs [P], outflow [P, n]
    """

    def __init__(self, net: DistributedPolicyNet):
        super().__init__()
        self.net = net

    def forward(self, observation: torch.Tensor, inflow: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logits, outflow = self.net(observation, inflow)
        return torch.softmax(logits, dim=-1), outflow


def metadata_path(program: str | Path) -> Path:
    """Where the metadata of a program file lives: ``agent.pt2`` -> ``agent.pt2.json``."""
    return Path(f"{program}.json")


def shield_path(program: str | Path) -> Path:
    """Where the shield program of a program file lives: ``agent.pt2`` -> ``agent.shield.pt2``."""
    program = Path(program)
    return program.with_name(f"{program.stem}.shield{program.suffix}")


def program_format(out: str | Path, format: str | None) -> str:
    """The export format, from ``format`` or else from the suffix of ``out``; a ValueError
    names a suffix that does not fit."""
    suffix = Path(out).suffix
    if format is None:
        by_suffix = {s: f for f, s in SUFFIXES.items()}
        if suffix not in by_suffix:
            allowed = ", ".join(f"{s} ({f})" for f, s in SUFFIXES.items())
            raise ValueError(f"--out must end in one of {allowed}, got {str(out)!r}")
        return by_suffix[suffix]
    if format not in SUFFIXES:
        raise ValueError(f"format must be one of {sorted(SUFFIXES)}, got {format!r}")
    if suffix != SUFFIXES[format]:
        raise ValueError(f"--out must end in {SUFFIXES[format]} for format {format!r}, got {str(out)!r}")
    return format


def agent_metadata(payload: dict, net: DistributedPolicyNet, *, format: str, program: Path, source: Path) -> dict:
    """Everything besides the program that one robot needs (JSON-serialisable)."""
    task = get_task(payload["task"])
    geometry = BinGeometry.from_mapping(payload["env_params"], source=f"{source}: env_params").as_dict()
    env_config = (payload.get("config") or {}).get("env", {})
    params = dict(env_config.get("params", {}))
    k = env_config.get("num_agents", 10)  # the training size: it fits every option the run used
    observe = ckpt.observed_blocks(payload)
    env = make_env(task.name, num_agents=k if isinstance(k, int) else 10, batch_size=[1], seed=0,
                   expert_labels=False, **{**params, **geometry, "observe": observe})
    meta = {
        "format": FORMAT,
        "program": {"file": program.name, "format": format},
        "task": payload["task"],
        "obs_dim": net.obs_dim,
        "observation_blocks": [*task.observation_blocks, *observe],
        "observe": observe,
        "num_bins": net.num_bins,
        "comm_size": net.comm_size,
        "aggregate": net.aggregate,
        "inflow_shape": list(net.inflow_shape),
        "self_messages": net.self_messages,
        **geometry,
        "action_centres": env.action_centres.tolist(),
        "gains": env.gains.as_dict(),
        "eps": getattr(env, "eps", None),
        "source": {"checkpoint": source.name, "sha256": hashlib.sha256(source.read_bytes()).hexdigest(),
                   "iteration": payload.get("iteration")},
        "versions": ckpt.library_versions(),
    }
    return meta


def _save_program(module: nn.Module, example: tuple[torch.Tensor, ...], out: Path, format: str, *,
                  inputs: tuple[str, ...], outputs: tuple[str, ...], dynamic: dict[str, int] | None = None) -> None:
    """Write ``module`` as a program; ``dynamic`` {input name: dimension} of a size that
    changes from call to call (the shield's number of neighbours)."""
    dynamic = dynamic or {}
    if format == "export":
        dim = torch.export.Dim("neighbours", min=0, max=1 << 20)
        shapes = tuple({dynamic[name]: dim} if name in dynamic else None for name in inputs)
        torch.export.save(torch.export.export(module, example, dynamic_shapes=shapes if dynamic else None), out)
    elif format == "torchscript":
        torch.jit.save(torch.jit.trace(module, example), out)
    else:
        if importlib.util.find_spec("onnx") is None:  # optional: not a dependency of swarm-rl
            raise ValueError("ONNX export needs the onnx package (pip install onnx)")
        with warnings.catch_warnings():  # the TorchScript-based exporter needs only onnx
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(module, example, out, dynamo=False, input_names=list(inputs), output_names=list(outputs),
                              dynamic_axes={name: {axis: "neighbours"} for name, axis in dynamic.items()})


def _save_shield(meta: dict, out: Path, format: str) -> dict:
    """Write the robot's connectivity shield beside ``out``; its entry of the metadata."""
    centres = torch.tensor(meta["action_centres"], dtype=torch.float32)
    shield = AgentShield(centres, d_lim=meta["d_lim"], **meta["gains"]).eval()
    example = (torch.zeros(len(centres)), torch.zeros(2), torch.zeros(3, 2), torch.zeros(3, 2),
               torch.ones(3, dtype=torch.bool))
    path = shield_path(out)
    _save_program(shield, example, path, format, inputs=SHIELD_INPUTS, outputs=("action",),
                  dynamic={"offsets": 0, "velocities": 0, "seen": 0})
    return {"file": path.name, "format": format, "inputs": list(SHIELD_INPUTS)}


@torch.no_grad()
def export_agent(checkpoint: str | Path, out: str | Path, *, format: str | None = None) -> tuple[Path, Path]:
    """Write the single-agent program of ``checkpoint`` to ``out`` and its metadata next to
    it (and the shield program, :func:`shield_path`); returns the program's and the
    metadata's paths. ``format`` (``export``, ``torchscript`` or ``onnx``) defaults to
    the one of ``out``'s suffix."""
    out = Path(out)
    format = program_format(out, format)
    payload = ckpt.load(checkpoint, require=ckpt.POLICY_FIELDS)
    net = ckpt.build_net(payload).requires_grad_(False)
    agent = AgentNet(net).eval()
    example = (torch.zeros(net.obs_dim, device="cpu"), torch.zeros(*net.inflow_shape, device="cpu"))  # a CPU program
    out.parent.mkdir(parents=True, exist_ok=True)
    _save_program(agent, example, out, format, inputs=("observation", "inflow"), outputs=("probs", "outflow"))
    meta = agent_metadata(payload, net, format=format, program=out, source=Path(checkpoint))
    meta["shield"] = _save_shield(meta, out, format)
    meta_path = metadata_path(out)
    meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    return out, meta_path
