"""DAgger's replay buffer, packed: what the unroll reads of a segment, in few bytes.

A recorded segment (``l`` steps of one swarm) is what :func:`~swarm_rl.modules.unroll.unroll`
and the imitation loss read: every step's observation, neighbour bins, expert label and
episode-start flag, and the message inflow of the segment's *first* step only (the unroll
recomputes every later message). :func:`pack` keeps just that, with

* the first step's inflow at half precision (``float16``: the messages are ``tanh``
  outputs and bin means of them, in [-1, 1], so the rounding is below 5e-4);
* the integer-valued entries (bin counts, bins, labels) in the narrowest integer type
  that holds their range, checked exactly at every pack.

Every segment of a run, before and after a resume, goes through the same packing, so a
resumed run stays bit-identical to an uninterrupted one. With the default rendezvous
sizes (K = 10, P = 9, n = 25, l = 6) a segment packs into 5.7 kB instead of 61.5 kB, and
the full 8000-segment buffer of a training checkpoint into 46 MB instead of 492 MB.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from swarm_rl import keys

STEPS = "steps"  # [N, l] per-step entries
INFLOW = "inflow"  # [N, K, *inflow_shape] float16, the first step's message inflow
STEP_KEYS = (keys.OBSERVATION, keys.NEIGHBOUR_BINS, keys.IS_INIT, keys.EXPERT_ACTION)
OPTIONAL_KEYS = (keys.ALLOWED_ACTIONS,)  # kept (as they are: bool) when the segments hold them


def integer_dtype(high: int) -> torch.dtype:
    """The narrowest integer type that holds every value in [0, high]."""
    for dtype in (torch.uint8, torch.int16, torch.int32):
        if high <= torch.iinfo(dtype).max:
            return dtype
    return torch.int64


class SegmentPacker:
    """Packs ``[N, l]`` segments of a swarm of ``num_agents`` with ``num_bins`` bins into
    ``[N]`` TensorDicts and back.

    ``observation`` entries must be integer counts in [0, num_agents] (both tasks' bin
    counts are); ``pack`` raises a ValueError naming the key otherwise, instead of
    rounding silently.
    """

    def __init__(self, *, num_agents: int, num_bins: int):
        self.narrow = {
            keys.OBSERVATION: integer_dtype(num_agents),
            keys.NEIGHBOUR_BINS: integer_dtype(num_bins),  # P: "not a neighbour"
            keys.EXPERT_ACTION: integer_dtype(num_bins - 1),
        }

    def pack(self, segments: TensorDictBase) -> TensorDict:
        """``[N, l]`` segments (``STEP_KEYS``, those of ``OPTIONAL_KEYS`` they hold, and
        ``keys.MESSAGE``) -> ``[N]`` packed."""
        steps = segments.select(*STEP_KEYS, *OPTIONAL_KEYS, strict=False).clone(False)
        missing = [key for key in STEP_KEYS if key not in steps.keys(True)]
        if missing:
            raise KeyError(f"replay buffer: the segments lack {missing}")
        for key, dtype in self.narrow.items():
            value = steps.get(key)
            packed = value.to(dtype)
            if not torch.equal(packed.to(value.dtype), value):
                raise ValueError(f"replay buffer: {key!r} holds values that {dtype} cannot store exactly "
                                 f"(range {value.min().item()}..{value.max().item()}); the packed buffer "
                                 "stores integer bin counts, bins and labels only")
            steps.set(key, packed)
        inflow = segments.get(keys.MESSAGE)[:, 0].to(torch.float16)
        return TensorDict({STEPS: steps, INFLOW: inflow}, batch_size=segments.shape[:1])

    @staticmethod
    def unpack(packed: TensorDictBase) -> TensorDict:
        """``[N]`` packed -> ``[N, l]`` segments as the unroll reads them (float32
        observations, int64 bins and labels, the inflow at every step: only step 0 is read)."""
        steps = packed.get(STEPS)
        length = steps.shape[1]
        out = TensorDict({
            keys.OBSERVATION: steps.get(keys.OBSERVATION).to(torch.float32),
            keys.NEIGHBOUR_BINS: steps.get(keys.NEIGHBOUR_BINS).to(torch.int64),
            keys.EXPERT_ACTION: steps.get(keys.EXPERT_ACTION).to(torch.int64),
            keys.IS_INIT: steps.get(keys.IS_INIT),
        }, batch_size=steps.shape)
        for key in OPTIONAL_KEYS:
            if key in steps.keys(True):
                out.set(key, steps.get(key))
        inflow = packed.get(INFLOW).to(torch.float32)
        out.set(keys.MESSAGE, inflow.unsqueeze(1).expand(inflow.shape[0], length, *inflow.shape[1:]))
        return out


class PackedReplayBuffer:
    """A torchrl ``TensorDictReplayBuffer`` of packed segments: ``extend`` takes and
    ``sample`` returns ``[N, l]`` segments (on ``device``); ``state_dict`` is what a
    checkpoint stores. The packed segments stay in CPU memory whatever the device (their
    sampling draws from the CPU generator, so a run samples alike on every device)."""

    def __init__(self, *, capacity: int, batch_size: int, num_agents: int, num_bins: int,
                 device: torch.device | str = "cpu"):
        self.packer = SegmentPacker(num_agents=num_agents, num_bins=num_bins)
        self.device = torch.device(device)
        self.buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(capacity, device="cpu"), batch_size=batch_size)

    def __len__(self) -> int:
        return len(self.buffer)

    def extend(self, segments: TensorDictBase) -> None:
        self.buffer.extend(self.packer.pack(segments).to("cpu"))

    def sample(self) -> TensorDict:
        return self.packer.unpack(self.buffer.sample().to(self.device))  # widened on the device: fewer bytes moved

    def state_dict(self) -> dict:
        return self.buffer.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.buffer.load_state_dict(state)
