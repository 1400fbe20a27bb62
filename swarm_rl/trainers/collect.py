"""The collector both trainers use: one torchrl collector, on one process or on several.

``make_collection`` gives a :class:`Collection` whose ``batch(iteration)`` is the
``[num_envs, steps]`` batch of that iteration, whatever runs the swarms:

- ``workers = 1`` (local): a torchrl ``Collector`` on the trainer's own env, exactly the
  collector the trainers always had; its env generator and torch's RNG carry over from
  batch to batch (the checkpoint saves both).
- ``workers = W > 1`` (local): a ``MultiSyncCollector``; worker ``w`` simulates its share
  of the swarms (:func:`split_envs`, 1 torch thread each) and the batch is their
  concatenation along the swarms. Before every batch the policy's weights (with the
  mixture's ``beta``) go to the workers and the workers are reseeded from
  ``batch_seed(seed, iteration)``; torchrl gives each worker its own seed from it, for its
  env generator and its torch RNG (the sampled actions, the mixture), and resets the envs.
  A batch is then a function of the weights, the seed, the iteration and ``W`` only: a run
  repeats exactly with the same ``W``, and a resumed run continues exactly. Another ``W`` splits the swarms
  otherwise and draws other starts: another (equally valid) run.
- ``backend = "ray"``: torchrl's ``RayCollector`` with one remote collector per worker
  (:class:`SeededCollector`), reseeded the same way; it collects the same batches as the
  local ``W``-worker collector (``num_envs`` must split evenly).
- ``prefetch`` (local worker processes, ``W >= 1``): the workers collect the next batch
  while the trainer updates on this one, so collection and update run on two cores at
  once. The next batch is then collected with the weights *before* the update of this
  batch (one batch stale): fine for DAgger, whose labels come from the expert whatever
  acted, not for on-policy PPO. The weights a batch in flight was started with are part
  of the checkpoint (:meth:`Collection.sent_weights`), so a resumed run continues exactly.
"""

from __future__ import annotations

import importlib.util
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import timedelta

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.envs.utils import ExplorationType
from torchrl.weight_update import SharedMemWeightSyncScheme

from swarm_rl.tasks import make_env
from swarm_rl.modules.policy import message_primer
from swarm_rl.parallel import available_cpus, start_method

BACKENDS = ("local", "ray")
EXPLORATIONS = {"random": ExplorationType.RANDOM, "deterministic": ExplorationType.DETERMINISTIC}


def resolve_workers(value, *, num_envs: int, resumed: int | None = None, cpus: int | None = None) -> int:
    """``collector.workers`` as a count: ``"auto"`` is every available core, at most one
    worker per swarm; an integer is taken as it is (``1 <= W <= num_envs``). ``resumed``:
    the count of the checkpoint being resumed, which ``"auto"`` keeps and another integer
    may not change (the run would not continue exactly)."""
    if value == "auto":
        if resumed is not None:
            return resumed
        return max(1, min(available_cpus() if cpus is None else cpus, num_envs))
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= num_envs:
        raise ValueError(f"config field collector.workers must be 'auto' or an integer in [1, env.num_envs = "
                         f"{num_envs}], got {value!r}")
    if resumed is not None and value != resumed:
        raise ValueError(f"config field collector.workers: the checkpoint was collected by {resumed} worker(s); "
                         f"resume with collector.workers={resumed} (or auto) to continue it exactly, got {value}")
    return value


def split_envs(num_envs: int, workers: int) -> list[int]:
    """Swarms per worker: as even as possible, the larger shares first (10, 3 -> 4, 3, 3)."""
    share, extra = divmod(num_envs, workers)
    return [share + (w < extra) for w in range(workers)]


def batch_seed(seed: int, iteration: int) -> int:
    """The seed of batch ``iteration`` of a run seeded ``seed`` (independent streams per
    batch, from numpy's ``SeedSequence``)."""
    return int(np.random.SeedSequence([seed, iteration]).generate_state(1)[0])


@dataclass(frozen=True)
class WorkerEnv:
    """Builds one worker's env (picklable: workers call it in their own process): the
    task's env of ``num_envs`` swarms with ``InitTracker`` and the message primer. Its
    seed is set by the collector before every batch."""

    task: str
    num_agents: int
    num_envs: int
    inflow_shape: tuple[int, ...]
    env_kwargs: dict = field(default_factory=dict)

    def __call__(self) -> TransformedEnv:
        base = make_env(self.task, num_agents=self.num_agents, batch_size=[self.num_envs], seed=0,
                        **self.env_kwargs)
        return training_env(base, self.inflow_shape)


def training_env(base_env, inflow_shape, *, device=None) -> TransformedEnv:
    """``base_env`` with the transforms the learned policy needs while collecting."""
    primer = message_primer(inflow_shape, base_env.num_agents, device=device)
    return TransformedEnv(base_env, Compose(InitTracker(), primer))


# How long the Ray backend's weight sync waits for every collector to join its process
# group: torchrl's own wait for workers to be ready. Its module default, a minute, is shorter
# than Ray worker processes take to start and import torch on a busy machine.
RAY_CONNECT_TIMEOUT = timedelta(minutes=5)


def patient_ray_weight_sync() -> None:
    """Let torchrl's Ray weight sync (its process group and store) wait up to
    :data:`RAY_CONNECT_TIMEOUT`; called in the trainer's process and in every remote
    collector, the two ends of the group."""
    from torchrl.weight_update import _ray

    if hasattr(_ray, "_DIST_TIMEOUT"):
        _ray._DIST_TIMEOUT = max(_ray._DIST_TIMEOUT, RAY_CONNECT_TIMEOUT)


class SeededCollector(Collector):
    """The remote collector of the Ray backend: its ``set_seed`` does what
    ``MultiSyncCollector.set_seed`` does in each local worker (seed the env and the
    process's torch RNG, the policy's sampling, then reset), so both backends collect the
    same batches."""

    def __init__(self, *args, **kwargs):
        patient_ray_weight_sync()
        super().__init__(*args, **kwargs)

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        torch.manual_seed(seed)
        next_seed = super().set_seed(seed, static_seed=static_seed)
        self.reset()
        return next_seed


class Collection:
    """``batch(iteration)``: the next ``[num_envs, steps]`` batch; ``shutdown()`` at the end.

    With ``reseed`` (worker processes) the policy's weights are sent and the workers reseeded
    from ``batch_seed(seed, iteration)`` before each batch. With ``prefetch`` (worker
    processes only) ``start(iteration)`` sends them and lets the workers collect in the
    background while the caller goes on; ``result()`` waits for that batch. ``batch`` is
    the two in a row."""

    def __init__(self, collector, *, seed: int, threads: int, reseed: bool, stacked: bool = False,
                 policy=None, prefetch: bool = False):
        if prefetch and (not reseed or policy is None):
            raise ValueError("prefetch needs worker processes and their policy "
                             "(the in-process collector runs in the caller)")
        self.collector, self.seed, self.threads = collector, seed, threads
        self.reseed, self.stacked, self.prefetch = reseed, stacked, prefetch
        self.policy = policy
        self._batches = iter(collector)
        self._started = False
        self._pending: Future | None = None  # the batch the background thread collects
        self._sent: dict | None = None
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="collect") if prefetch else None

    def start(self, iteration: int, weights: dict | None = None) -> None:
        """Send the policy's weights (or ``weights``, a :meth:`sent_weights` of a checkpoint)
        and the seed of batch ``iteration`` and start collecting it (in the background with
        ``prefetch``, else in :meth:`result`)."""
        if self._started:
            raise RuntimeError("a batch is already being collected: call result() first")
        if self.reseed:
            current = None
            if weights is not None:
                current = {k: v.clone() for k, v in self.policy.state_dict().items()}
                self.policy.load_state_dict(weights)
            if self.prefetch:  # what a checkpoint needs to restart the batch in flight
                self._sent = {k: v.detach().clone() for k, v in self.policy.state_dict().items()}
            self.collector.update_policy_weights_()
            if current is not None:
                self.policy.load_state_dict(current)
            self.collector.set_seed(batch_seed(self.seed, iteration))
        self._started = True
        if self.prefetch:
            self._pending = self._thread.submit(next, self._batches)

    def result(self) -> TensorDictBase:
        """The batch :meth:`start` began."""
        if not self._started:
            raise RuntimeError("no batch is being collected: call start(iteration) first")
        pending, self._pending, self._started = self._pending, None, False
        data = pending.result() if pending is not None else next(self._batches)
        return data.flatten(0, 1) if self.stacked else data  # Ray: [W, E / W, T] -> [E, T]

    def batch(self, iteration: int) -> TensorDictBase:
        self.start(iteration)
        return self.result()

    def sent_weights(self) -> dict | None:
        """With ``prefetch``, the policy's state dict as sent with the last :meth:`start` (the
        batch in flight between two batches); else ``None``."""
        return self._sent

    def shutdown(self) -> None:
        if self._pending is not None:
            self._pending.result()  # let the workers finish the batch in flight
        if self._thread is not None:
            self._thread.shutdown()
        self.collector.shutdown()
        torch.set_num_threads(self.threads)  # the multi-process collectors change it on shutdown


def make_collection(
    *,
    base_env,
    env_kwargs: dict,
    inflow_shape: tuple[int, ...],
    policy,
    steps: int,
    seed: int,
    workers: int = 1,
    backend: str = "local",
    ray_address: str | None = None,
    threads: int = 1,
    device: torch.device | str = "cpu",
    exploration: str = "random",
    prefetch: bool = False,
) -> Collection:
    """The collection of a run on ``base_env`` (``num_envs`` swarms seeded ``seed``).

    ``env_kwargs``: what ``base_env`` was built with besides task, K, batch and seed (plain
    containers: the workers rebuild their shares from it). ``workers = 1`` collects on
    ``base_env`` itself, on ``device``; otherwise ``base_env`` only describes the run, and
    the workers simulate on the CPU (a GPU run collects with one worker). ``exploration``:
    how the learner acts, ``"random"`` (sampled) or ``"deterministic"`` (most likely action).
    ``prefetch``: collect in worker processes (``workers`` of them, 1 included) a batch
    ahead of the trainer (:class:`Collection`; the CPU only)."""
    if backend not in BACKENDS:
        raise ValueError(f"config field collector.backend must be one of {BACKENDS}, got {backend!r}")
    if exploration not in EXPLORATIONS:
        raise ValueError(f"config field collector.exploration must be one of {tuple(EXPLORATIONS)}, "
                         f"got {exploration!r}")
    num_envs = base_env.batch_size[0]
    common = dict(total_frames=-1, reset_at_each_iter=True, exploration_type=EXPLORATIONS[exploration])
    if backend == "local" and workers == 1 and not prefetch:
        collector = Collector(training_env(base_env, inflow_shape, device=device), policy,
                              frames_per_batch=num_envs * steps, device=device,
                              auto_register_policy_transforms=False, **common)
        return Collection(collector, seed=seed, threads=threads, reseed=False)
    if torch.device(device).type != "cpu":
        raise ValueError(f"config field collector.workers: collection workers run on the CPU only; device "
                         f"{device} collects with collector.workers=1, collector.prefetch=false and "
                         f"collector.backend=local")
    if prefetch and backend != "local":
        raise ValueError("config field collector.prefetch: prefetching runs local worker processes; "
                         "set collector.prefetch=false with collector.backend=ray")
    common["reset_at_each_iter"] = False  # the reset of set_seed, before every batch, starts it
    shares = split_envs(num_envs, workers)
    makers = [WorkerEnv(task=base_env.task, num_agents=base_env.num_agents, num_envs=n,
                        inflow_shape=tuple(inflow_shape), env_kwargs=env_kwargs) for n in shares]
    if backend == "ray":
        collector = _ray_collector(makers, policy, steps=steps, ray_address=ray_address, common=common)
        return Collection(collector, seed=seed, threads=threads, reseed=True, stacked=True, policy=policy)
    start_method()  # torchrl starts its workers with the global start method
    collector = MultiSyncCollector(
        makers, policy, frames_per_batch=[n * steps for n in shares], cat_results=0, use_buffers=True,
        num_threads=threads, num_sub_threads=1, auto_register_policy_transforms=False,
        weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)}, **common,
    )
    return Collection(collector, seed=seed, threads=threads, reseed=True, policy=policy, prefetch=prefetch)


def _ray_collector(makers: list[WorkerEnv], policy, *, steps: int, ray_address: str | None, common: dict):
    """``RayCollector``, one remote :class:`SeededCollector` (1 CPU) per worker, joining the
    Ray cluster at ``ray_address`` (``None``: the running one, else a new local one on
    127.0.0.1)."""
    if importlib.util.find_spec("ray") is None:
        raise ValueError("config field collector.backend=ray needs Ray: pip install 'swarm-rl[ray]'")
    from torchrl.collectors.distributed import RayCollector
    patient_ray_weight_sync()
    if len({m.num_envs for m in makers}) > 1:
        raise ValueError(f"config field collector.backend=ray needs env.num_envs divisible by collector.workers, "
                         f"got shares {[m.num_envs for m in makers]}")
    if ray_address is None:
        init = {"address": "local", "num_cpus": len(makers), "include_dashboard": False,
                "_node_ip_address": "127.0.0.1"}
    else:
        init = {"address": ray_address}
    common = {**common, "total_frames": 2**62}  # RayCollector reads -1 as "no frames", not as "endless"
    return RayCollector(
        makers, policy, frames_per_batch=sum(m.num_envs for m in makers) * steps, sync=True,
        collector_class=SeededCollector, collector_kwargs={"auto_register_policy_transforms": False},
        ray_init_config={**init, "log_to_driver": False}, remote_configs={"num_cpus": 1},
        **common,
    )
