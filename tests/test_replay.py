"""The packed DAgger replay buffer: what the unroll reads survives packing, in few bytes."""

import pytest
import torch
from tensordict import TensorDict

from swarm_rl import keys
from swarm_rl.modules.policy import DistributedPolicyNet
from swarm_rl.modules.unroll import unroll
from swarm_rl.trainers.replay import PackedReplayBuffer, SegmentPacker, integer_dtype


def _segments(n=5, length=6, k=10, p=9, comm=25, seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({
        keys.OBSERVATION: torch.randint(0, k + 1, (n, length, k, p), generator=g).float(),
        keys.NEIGHBOUR_BINS: torch.randint(0, p + 1, (n, length, k, k), generator=g),
        keys.EXPERT_ACTION: torch.randint(0, p, (n, length, k), generator=g),
        keys.IS_INIT: torch.rand(n, length, 1, generator=g) < 0.2,
        keys.MESSAGE: torch.rand(n, length, k, p, comm, generator=g) * 2 - 1,
    }, batch_size=[n, length])


def test_unpacking_gives_back_every_step_and_the_first_inflow_at_half_precision():
    segments = _segments()
    out = SegmentPacker(num_agents=10, num_bins=9).unpack(SegmentPacker(num_agents=10, num_bins=9).pack(segments))
    for key in (keys.OBSERVATION, keys.NEIGHBOUR_BINS, keys.EXPERT_ACTION, keys.IS_INIT):
        assert out.get(key).dtype == segments.get(key).dtype
        assert torch.equal(out.get(key), segments.get(key))
    first = segments.get(keys.MESSAGE)[:, 0]
    assert torch.equal(out.get(keys.MESSAGE)[:, 0], first.half().float())
    assert (out.get(keys.MESSAGE)[:, 0] - first).abs().max() < 5e-4


def test_the_unroll_of_a_packed_segment_is_the_unroll_with_a_rounded_first_inflow():
    net = DistributedPolicyNet(obs_dim=9, num_bins=9, comm_size=25, hidden=[16], aggregate="concat")
    segments = _segments()
    packer = SegmentPacker(num_agents=10, num_bins=9)
    rounded = segments.clone()
    rounded.get(keys.MESSAGE)[:, 0] = segments.get(keys.MESSAGE)[:, 0].half().float()
    assert torch.equal(unroll(net, packer.unpack(packer.pack(segments))), unroll(net, rounded))


def test_values_the_packing_cannot_hold_exactly_are_an_error():
    segments = _segments()
    segments.get(keys.OBSERVATION)[0, 0, 0, 0] = 0.5  # a noisy, non-integer count
    with pytest.raises(ValueError, match="observation.*cannot store exactly"):
        SegmentPacker(num_agents=10, num_bins=9).pack(segments)


def test_integer_types_are_the_narrowest_that_hold_the_range():
    assert integer_dtype(9) == torch.uint8 and integer_dtype(255) == torch.uint8
    assert integer_dtype(256) == torch.int16 and integer_dtype(10_000) == torch.int16
    assert integer_dtype(40_000) == torch.int32
    segments = _segments(k=300, p=9, comm=2, n=2, length=3)
    packed = SegmentPacker(num_agents=300, num_bins=9).pack(segments)
    assert packed[("steps", *keys.OBSERVATION)].dtype == torch.int16


def test_a_default_sized_segment_packs_into_under_6_kb_with_one_inflow():
    buffer = PackedReplayBuffer(capacity=100, batch_size=4, num_agents=10, num_bins=9)
    buffer.extend(_segments(n=100))
    tensors = [v for v in buffer.buffer.storage._storage.values(include_nested=True, leaves_only=True)]
    per_segment = sum(t.element_size() * t[0].numel() for t in tensors)
    assert per_segment < 6000  # 61.5 kB unpacked (every step's inflow, float32, int64 bins)
    assert buffer.buffer.storage._storage["inflow"].shape == (100, 10, 9, 25)


def test_a_saved_buffer_samples_the_same_segments_after_loading(tmp_path):
    buffer = PackedReplayBuffer(capacity=8, batch_size=3, num_agents=10, num_bins=9)
    buffer.extend(_segments(n=5, seed=1))
    buffer.extend(_segments(n=5, seed=2))  # wraps around: the writer's cursor matters
    torch.save(buffer.state_dict(), tmp_path / "buffer.pt")
    again = PackedReplayBuffer(capacity=8, batch_size=3, num_agents=10, num_bins=9)
    again.load_state_dict(torch.load(tmp_path / "buffer.pt", weights_only=True))
    again.extend(_segments(n=2, seed=3))
    buffer.extend(_segments(n=2, seed=3))
    torch.manual_seed(0)
    a = buffer.sample()
    torch.manual_seed(0)
    b = again.sample()
    assert len(again) == len(buffer) == 8
    assert (a == b).all()
