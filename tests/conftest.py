import os

import pytest

from swarm_rl import allocator, numerics

numerics.pin()  # before torch's first kernel: the tests compute as the CLI's subprocesses do
allocator.keep_freed_memory()  # and allocate as they do

import torch  # noqa: E402


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _strict_device_everywhere():
    """``SWARM_RL_STRICT_DEVICE=1 pytest``: every test inside ``strict_device`` (swarm-rl's
    device-less tensors on meta, failing at first use; tests that start subprocesses check
    only their own process)."""
    if os.environ.get("SWARM_RL_STRICT_DEVICE") != "1":
        yield
        return
    from swarm_rl.devices import strict_device

    with strict_device():
        yield


@pytest.fixture
def tiny_run() -> list[str]:
    """Overrides of a training run of one batch (4 updates, no second phase) on 3-agent
    swarms, no periodic evaluation, a 2-trial final table at K = 3 (episodes of at most 40
    steps), no logger (append the task and the run folder)."""
    return ["env.num_agents=3", "env.num_envs=2", "collector.prefetch=false", "env.params={horizon: 40}",
            "collector.steps_per_batch=6", "loss.segment_length=3", "buffer.updates=4", "model.hidden=[8]",
            "comm_size=2", "eval.interval=0", "eval.final_agents=[3]", "eval.final_trials=2",
            "eval.baselines=[centralized]", "logger.backend=none", "train.iterations=1", "eval.workers=1",
            "curriculum=[]"]


@pytest.fixture
def train_until_killed():
    """``train_until_killed(args, out_dir, iterations=N)``: see :func:`_train_until_killed`."""
    return _train_until_killed


@pytest.fixture
def start_cli():
    """``start_cli(argv)``: see :func:`_start_cli`."""
    return _start_cli


def _cli(argv: list[str]) -> None:
    import sys

    from swarm_rl.cli import main

    sys.exit(main(argv))


def _start_cli(argv: list[str]):
    """``swarm-rl argv`` in a process of its own, started: forked from the package's
    forkserver (which imported torch once, with the kernels the tests pin) rather than a
    fresh interpreter, whose imports take seconds; the CLI's own fresh start is tested
    elsewhere. Returns the ``multiprocessing`` process (``exitcode``: the CLI's status)."""
    import multiprocessing

    from swarm_rl.parallel import start_method

    process = multiprocessing.get_context(start_method()).Process(target=_cli, args=(argv,))
    process.start()
    return process


def _train_until_killed(args: list[str], out_dir, *, iterations: int, after: int = 3) -> int:
    """Run ``swarm-rl train args`` in a process of its own (:func:`_start_cli`), SIGKILL it
    once its checkpoint in ``out_dir`` holds at least ``after`` batches, and return the
    batches it kept."""
    import os
    import signal
    import time

    from swarm_rl.io import checkpoint as ckpt

    checkpoint = out_dir / "checkpoint.pt"
    proc = _start_cli(["train", "--no-progress", *args])
    deadline = time.time() + 600  # a hang guard, not a speed limit (loaded machines take minutes)
    try:
        while time.time() < deadline and proc.is_alive():
            if checkpoint.exists() and ckpt.load(checkpoint)["iteration"] >= after:
                break
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.join()
    stopped_at = ckpt.load(checkpoint)["iteration"]
    assert after <= stopped_at < iterations, "the run was not interrupted mid-way"
    return stopped_at


def pytest_collection_modifyitems(config, items):
    """The tests marked ``slow`` first (a stable sort), so that pytest-xdist spreads them over
    its workers before the many quick ones instead of leaving one last on a single worker."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
