"""Training time: seconds per DAgger batch and per PPO iteration of a config, on a device.

Runs the two trainers as ``swarm-rl train`` does (``dagger.py``, then ``finetune_ppo.py``
from a random initialisation) for ``--warmup + --batches`` collector batches each, and
reports the median over the timed batches of the trainers' own per-batch metrics:
``time/collect_s`` (the collector's batch: env steps, expert labels, policy) and
``time/update_s`` (the segments' updates: unroll, loss, Adam; PPO adds GAE). The first
``--warmup`` batches are dropped (allocations; on a GPU, kernel selection and caching).
Periodic evaluation is off and the final evaluation is one trial at the training K (it
is not timed). PPO runs with ``ppo.critic_warmup=0`` unless overridden, so that every
timed iteration updates the policy.

On a GPU the per-batch total is exact (every update ends in ``.item()``, which waits for
the GPU), while the split between collect and update may shift work queued at the end of
the collection into the update.

    python benchmarks/train_time.py                                  # rendezvous defaults, cpu
    python benchmarks/train_time.py --device cuda
    python benchmarks/train_time.py --task particle_assignment --batches 3 env.num_envs=100
"""

from __future__ import annotations

import argparse
import contextlib
import io
import platform
import statistics
import tempfile


def _config(task: str, stage: str, device: str, iterations: int, out_dir: str, overrides: list[str]):
    from swarm_rl.trainers.config import load_config

    stage_fields = ["stage=finetune", "init=none", "ppo.critic_warmup=0"] if stage == "finetune" else []
    base = [f"task={task}", *stage_fields, f"device={device}", "logger.backend=none", "eval.interval=0",
            "eval.final_trials=1", "eval.baselines=[]", f"logger.out_dir={out_dir}"]
    first = load_config([*base, *overrides])
    timing = [f"train.iterations={iterations}", f"eval.final_agents=[{first.env.num_agents}]",
              f"logger.checkpoint_interval={iterations}"]
    return load_config([*base, *timing, *overrides])


def measure(task: str, stage: str, device: str, warmup: int, batches: int, overrides: list[str]) -> dict:
    import torch

    from swarm_rl.trainers import train

    with tempfile.TemporaryDirectory() as out_dir:
        cfg = _config(task, stage, device, warmup + batches, out_dir, overrides)
        if device.startswith("cuda"):
            torch.cuda.reset_peak_memory_stats()
        with contextlib.redirect_stdout(io.StringIO()):  # the final evaluation's table
            history = train(cfg, progress=False)["history"][warmup:]
    collect = statistics.median(m["time/collect_s"] for m in history)
    update = statistics.median(m["time/update_s"] for m in history)
    total = statistics.median(m["time/collect_s"] + m["time/update_s"] for m in history)
    peak = torch.cuda.max_memory_allocated() / 2**20 if device.startswith("cuda") else None
    return {"cfg": cfg, "collect_s": collect, "update_s": update, "total_s": total, "peak_gpu_mib": peak,
            "timed": len(history)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="config overrides of both stages")
    from swarm_rl.tasks import task_names

    parser.add_argument("--task", default="rendezvous", choices=task_names())
    parser.add_argument("--stages", default="imitation,finetune", help="comma-separated: imitation, finetune")
    parser.add_argument("--device", default="cpu", help="torch device: cpu (default), cuda, cuda:N")
    parser.add_argument("--batches", type=int, default=5, help="timed batches per stage")
    parser.add_argument("--warmup", type=int, default=1, help="untimed batches first")
    args = parser.parse_args()
    stages = [s for s in args.stages.split(",") if s]
    if not set(stages) <= {"imitation", "finetune"} or not stages:
        parser.error(f"--stages must list imitation and/or finetune, got {args.stages!r}")
    if args.batches < 1 or args.warmup < 0:
        parser.error("--batches must be >= 1 and --warmup >= 0")

    from swarm_rl import allocator, numerics

    numerics.pin()  # before torch's first kernel, as swarm-rl train does
    allocator.keep_freed_memory()
    import torch

    from swarm_rl.devices import check_device

    try:
        device = check_device(args.device, field="--device")
    except ValueError as error:
        parser.error(str(error))
    gpu = f", GPU {torch.cuda.get_device_name(device)}" if device.type == "cuda" else ""
    print(f"machine: {platform.machine()}, {numerics.cpu_model()}{gpu}, python {platform.python_version()}, "
          f"torch {torch.__version__}, device {device}")
    print(f"overrides: {' '.join(args.overrides) or '(none)'}; {args.warmup} warm-up + {args.batches} timed "
          "batches per stage, medians")
    print("| stage | task | device | K | B | steps/batch | threads | collect s | update s | s/batch | peak GPU MiB |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for stage in stages:
        try:
            r = measure(args.task, stage, str(device), args.warmup, args.batches, args.overrides)
        except ValueError as error:
            parser.error(str(error))
        cfg = r["cfg"]
        peak = "" if r["peak_gpu_mib"] is None else f"{r['peak_gpu_mib']:.0f}"
        name = "DAgger batch" if stage == "imitation" else "PPO iteration"
        print(f"| {name} | {args.task} | {device} | {cfg.env.num_agents} | {cfg.env.num_envs} | "
              f"{cfg.collector.steps_per_batch} | {cfg.train.threads} | {r['collect_s']:.3f} | {r['update_s']:.3f} | "
              f"{r['total_s']:.3f} | {peak} |", flush=True)


if __name__ == "__main__":
    main()
