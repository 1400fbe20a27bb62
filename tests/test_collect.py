import pytest
import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.envs import Compose, InitTracker, TransformedEnv

from swarm_rl import keys
from swarm_rl.cli import main as cli
from swarm_rl.tasks import make_env
from swarm_rl.modules.mixture import ExpertMixture
from swarm_rl.modules.policy import DistributedPolicyNet, make_actor, make_primer
from swarm_rl.io import checkpoint as ckpt
from swarm_rl.trainers.collect import batch_seed, make_collection, resolve_workers, split_envs
from swarm_rl.trainers.config import load_config
from swarm_rl.trainers.dagger import train

K, E, T = 3, 5, 6  # agents, swarms, steps per batch
TINY = [
    f"env.num_agents={K}", f"env.num_envs={E}", "collector.prefetch=false", "env.params={horizon: 40}",
    f"collector.steps_per_batch={T}", "loss.segment_length=3", "buffer.updates=4", "model.hidden=[16,16]",
    "comm_size=4", "eval.interval=0", "eval.final_agents=[3]", "eval.final_trials=2", "eval.baselines=[]",
    "logger.backend=none",
    "buffer.capacity=20", "buffer.batch_size=4", "curriculum=[]",
]


def _policy(base_env, beta=0.0):
    torch.manual_seed(1)
    net = DistributedPolicyNet(obs_dim=base_env.observation_dim, num_bins=base_env.num_bins, comm_size=4,
                               hidden=[16, 16])
    mixture = ExpertMixture(beta)
    return net, mixture, TensorDictSequential(make_actor(net), mixture)


def _collection(workers, beta=0.0, seed=3, exploration="random", prefetch=False):
    base = make_env("rendezvous", num_agents=K, batch_size=[E], seed=seed, expert_labels=True)
    net, mixture, policy = _policy(base, beta)
    collection = make_collection(base_env=base, env_kwargs={"expert_labels": True}, inflow_shape=net.inflow_shape,
                                 policy=policy, steps=T, seed=seed, workers=workers, exploration=exploration,
                                 prefetch=prefetch)
    return net, mixture, collection


def _same(a, b):
    return all(torch.equal(a[k], b[k]) for k in a.keys(True, True) if k != ("collector", "traj_ids"))


def test_split_envs_gives_every_swarm_to_one_worker_larger_shares_first():
    assert split_envs(10, 3) == [4, 3, 3]
    assert split_envs(10, 2) == [5, 5]
    assert split_envs(7, 7) == [1] * 7
    assert all(sum(split_envs(n, w)) == n for n in range(1, 12) for w in range(1, n + 1))


def test_batch_seeds_are_fixed_and_distinct_per_seed_and_batch():
    seeds = {batch_seed(s, i) for s in range(3) for i in range(50)}
    assert len(seeds) == 150
    assert batch_seed(2, 7) == batch_seed(2, 7)


def test_auto_workers_is_every_core_at_most_one_per_swarm_and_a_resume_keeps_its_count():
    assert resolve_workers("auto", num_envs=10, cpus=2) == 2
    assert resolve_workers("auto", num_envs=3, cpus=16) == 3
    assert resolve_workers("auto", num_envs=10, cpus=2, resumed=1) == 1
    assert resolve_workers(4, num_envs=10, resumed=4) == 4
    with pytest.raises(ValueError, match="collector.workers=1"):
        resolve_workers(2, num_envs=10, resumed=1)
    with pytest.raises(ValueError, match="collector.workers"):
        resolve_workers(11, num_envs=10)


def test_one_worker_collects_exactly_the_batches_of_the_trainers_former_collector():
    net, _, collection = _collection(workers=1)
    batches = []
    for i in range(3):
        batches.append(collection.batch(i))
        with torch.no_grad():
            net.mlp[-1].bias.add_(0.5)
    collection.shutdown()

    base = make_env("rendezvous", num_agents=K, batch_size=[E], seed=3, expert_labels=True)
    net, _, policy = _policy(base)
    env = TransformedEnv(base, Compose(InitTracker(), make_primer(net, K)))
    former = Collector(env, policy, frames_per_batch=E * T, total_frames=-1, reset_at_each_iter=True,
                       auto_register_policy_transforms=False)
    for i, batch in zip(range(3), former):
        assert batch.shape == (E, T) and _same(batch, batches[i])
        with torch.no_grad():
            net.mlp[-1].bias.add_(0.5)
    former.shutdown()


@pytest.mark.slow
def test_two_workers_repeat_their_batches_exactly_and_each_batch_draws_new_starts():
    runs = []
    for _ in range(2):
        _, _, collection = _collection(workers=2)
        runs.append([collection.batch(i) for i in range(2)])
        collection.shutdown()
    (a0, a1), (b0, b1) = runs
    assert a0.shape == (E, T)
    assert _same(a0, b0) and _same(a1, b1)
    first = a0[keys.POSITIONS][:, 0]  # [E, K, 2] the starts of each batch
    assert not torch.equal(first, a1[keys.POSITIONS][:, 0])
    assert not torch.equal(first[:2], first[3:])  # worker 1 (swarms 3, 4) drew other starts than worker 0


@pytest.mark.slow
def test_workers_act_with_the_weights_and_beta_of_the_latest_update():
    net, mixture, collection = _collection(workers=2, beta=1.0)
    driven_by_expert = collection.batch(0)
    mixture.beta = 0.0
    with torch.no_grad():
        net.mlp[-1].weight.zero_()
        net.mlp[-1].bias.zero_()
    learner = collection.batch(1)
    collection.shutdown()
    assert torch.equal(driven_by_expert[keys.ACTION], driven_by_expert[keys.EXPERT_ACTION])
    assert driven_by_expert[keys.LOGITS].abs().sum() > 0
    assert torch.equal(learner[keys.LOGITS], torch.zeros_like(learner[keys.LOGITS]))  # every worker saw the update
    assert not torch.equal(learner[keys.ACTION], learner[keys.EXPERT_ACTION])  # and beta = 0


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
def test_deterministic_exploration_collects_the_learners_most_likely_actions(workers):
    for exploration, argmax in (("deterministic", True), ("random", False)):
        _, _, collection = _collection(workers=workers, exploration=exploration)
        batch = collection.batch(0)
        collection.shutdown()
        most_likely = batch.get(keys.LOGITS).argmax(-1)
        assert torch.equal(batch.get(keys.ACTION), most_likely) is argmax


@pytest.mark.parametrize(("override", "rule"), [
    ("collector.exploration=mode", "collector.exploration"),
    ("collector.exploration=deterministic stage=finetune init=none", "must be 'random' with stage=finetune"),
    ("collector.workers=0", "collector.workers"), ("collector.workers=many", "collector.workers"),
    ("collector.workers=6", "env.num_envs = 5"), ("collector.backend=mpi", "collector.backend"),
    ("collector.workers=2 collector.backend=ray", "divide env.num_envs"), ("eval.workers=0", "eval.workers"),
    ("collector.prefetch=true collector.backend=ray", "set collector.prefetch=false with collector.backend=ray"),
    ("buffer.updates=-1", "buffer.updates"), ("train.lr_schedule=step", "train.lr_schedule"),
])
def test_bad_collector_config_is_a_one_line_error_naming_the_field(override, rule, capsys):
    assert cli(["train", *TINY, *override.split()]) == 2
    err = capsys.readouterr().err
    assert rule in err and err.count("\n") == 1


@pytest.mark.slow
def test_a_two_worker_ppo_run_repeats_exactly(tmp_path):
    from swarm_rl.trainers import finetune_ppo

    args = [*TINY, "stage=finetune", "init=none", "ppo.critic_hidden=[8]", "ppo.minibatch_size=4", "ppo.epochs=1",
            "ppo.critic_warmup=0", "collector.workers=2", "train.iterations=2"]
    runs = [finetune_ppo.train(load_config([*args, f"logger.out_dir={tmp_path / str(i)}"]), progress=False)
            for i in range(2)]
    assert runs[0]["history"][0]["collect/reward_per_step"] == runs[1]["history"][0]["collect/reward_per_step"]
    for x, y in zip(runs[0]["net"].state_dict().values(), runs[1]["net"].state_dict().values(), strict=True):
        assert torch.equal(x, y)
    assert ckpt.load(tmp_path / "0" / "checkpoint.pt")["workers"] == 2


@pytest.mark.slow
def test_a_prefetched_batch_is_the_worker_batch_of_the_weights_sent_before_the_update():
    net, _, prefetched = _collection(1, prefetch=True)
    sent = {k: v.clone() for k, v in net.state_dict().items()}
    prefetched.start(0)
    with torch.no_grad():  # an update while the batch is being collected must not reach it
        for p in net.parameters():
            p.add_(1.0)
    batch = prefetched.result()
    prefetched.shutdown()
    reference_net, _, reference = _collection(1, prefetch=True)
    reference_net.load_state_dict(sent)
    assert _same(batch, reference.batch(0))  # start and result in a row, the weights unchanged
    reference_net.load_state_dict(net.state_dict())
    assert not torch.equal(batch[keys.ACTION], reference.batch(0)[keys.ACTION])  # the weights do change a batch
    reference.shutdown()


@pytest.mark.slow
def test_a_killed_two_worker_run_resumes_exactly_and_only_with_two_workers(tmp_path, train_until_killed):
    """The prefetching counterpart, with a further swarm size collected beside, is in test_mix.py."""
    args = [*TINY, "collector.workers=2", "train.iterations=8", "logger.checkpoint_interval=1"]
    straight = train(load_config([*args, f"logger.out_dir={tmp_path / 'straight'}"]), progress=False)
    killed = tmp_path / "killed"
    stopped_at = train_until_killed([*args, f"logger.out_dir={killed}"], killed, iterations=8)
    assert ckpt.load(killed / "checkpoint.pt")["workers"] == 2
    resumed = train(load_config([*args, f"logger.out_dir={killed}"]), resume=True, progress=False)
    assert len(resumed["history"]) == 8 - stopped_at
    for x, y in zip(straight["net"].state_dict().values(), resumed["net"].state_dict().values(), strict=True):
        assert torch.equal(x, y)
    with pytest.raises(ValueError, match="collector.workers"):
        train(load_config([*TINY, "collector.workers=1", "train.iterations=9", f"logger.out_dir={killed}"]),
              resume=True, progress=False)


def test_collection_calls_out_of_order_and_impossible_prefetches_are_clear_errors():
    base = make_env("rendezvous", num_agents=K, batch_size=[E], seed=3, expert_labels=True)
    net, _, policy = _policy(base)
    common = dict(base_env=base, env_kwargs={"expert_labels": True}, inflow_shape=net.inflow_shape, policy=policy,
                  steps=T, seed=3)
    with pytest.raises(ValueError, match="collector.prefetch=false with collector.backend=ray"):
        make_collection(**common, backend="ray", workers=1, prefetch=True)
    with pytest.raises(ValueError, match="collector.prefetch=false"):
        make_collection(**common, device="meta", workers=1, prefetch=True)
    in_process = make_collection(**common)
    with pytest.raises(RuntimeError, match="call start"):
        in_process.result()
    in_process.start(0)
    with pytest.raises(RuntimeError, match="call result"):
        in_process.start(1)
    assert in_process.result().shape == (E, T)
    in_process.shutdown()
    with pytest.raises(ValueError, match="prefetch needs worker processes"):
        type(in_process)(in_process.collector, seed=3, threads=1, reseed=False, prefetch=True)


def test_the_ray_weight_sync_waits_minutes_for_its_workers_and_never_less(monkeypatch):
    from datetime import timedelta

    from torchrl.weight_update import _ray

    from swarm_rl.trainers.collect import RAY_CONNECT_TIMEOUT, patient_ray_weight_sync

    monkeypatch.setattr(_ray, "_DIST_TIMEOUT", timedelta(seconds=60))  # torchrl's module default
    patient_ray_weight_sync()
    assert _ray._DIST_TIMEOUT == RAY_CONNECT_TIMEOUT >= timedelta(minutes=5)
    monkeypatch.setattr(_ray, "_DIST_TIMEOUT", timedelta(hours=1))
    patient_ray_weight_sync()
    assert _ray._DIST_TIMEOUT == timedelta(hours=1)
