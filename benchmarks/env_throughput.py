"""Environment throughput: agent-steps per second with random actions, one thread.

Every (task, K, B, labels) configuration runs in a fresh process so that its peak
resident memory is its own. The loop is the collector's: ``step_and_maybe_reset``.

    python benchmarks/env_throughput.py                      # the full grid
    python benchmarks/env_throughput.py --agents 10 --batch 1024 --tasks rendezvous
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import platform
import resource
import time


def _measure(task: str, k: int, b: int, labels: bool, seconds: float, queue, cold_expert: bool = False) -> None:
    import torch

    torch.set_num_threads(1)
    from swarm_rl import keys
    from swarm_rl.envs import make_env

    env = make_env(task, num_agents=k, batch_size=[b], seed=0, expert_labels=labels)
    if cold_expert:  # the expert as it was before its warm start: one cold solve per swarm and step
        from swarm_rl.experts.laws import assignment_expert

        env._expert_entries = lambda state, failed, previous: {
            keys.EXPERT_ACTION: assignment_expert(state["positions"], state["targets"], env.action_centres)}
    gen = torch.Generator().manual_seed(0)
    td = env.reset()

    def step(td):
        td.set(keys.ACTION, torch.randint(env.num_bins, (b, k), generator=gen))
        _, td = env.step_and_maybe_reset(td)
        return td

    for _ in range(3):  # warm-up
        td = step(td)
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds or steps < 5:
        td = step(td)
        steps += 1
    rss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    queue.put({"steps_per_s": steps / elapsed, "agent_steps_per_s": steps * k * b / elapsed,
               "ms_per_step": 1e3 * elapsed / steps, "peak_rss_mib": rss_mib})


def measure(task: str, k: int, b: int, labels: bool, seconds: float, cold_expert: bool = False) -> dict:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_measure, args=(task, k, b, labels, seconds, queue, cold_expert))
    proc.start()
    result = queue.get()
    proc.join()
    return result


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", default="rendezvous,particle_assignment")
    parser.add_argument("--agents", type=_ints, default=[10, 100, 1000])
    parser.add_argument("--batch", type=_ints, default=[1, 32, 1024])
    parser.add_argument("--seconds", type=float, default=2.0, help="timed duration per configuration")
    parser.add_argument("--max-pairs", type=float, default=4e7,
                        help="skip configurations with more than this many agent pairs (B K^2)")
    parser.add_argument("--max-label-agents", type=int, default=200_000,
                        help="skip labelled particle-assignment runs with more agents (B K) than this")
    args = parser.parse_args()

    print(f"machine: {platform.machine()}, {platform.processor() or 'unknown cpu'}, "
          f"python {platform.python_version()}, 1 torch thread")
    print("| task | K | B | expert labels | agent-steps/s | ms/step | peak RSS MiB |")
    print("|---|---:|---:|---|---:|---:|---:|")
    for task in args.tasks.split(","):
        for k in args.agents:
            for b in args.batch:
                for labels in (False, True):
                    skip = b * k * k > args.max_pairs or (
                        labels and task == "particle_assignment" and (b * k > args.max_label_agents or k >= 1000 and b > 1)
                    )
                    if skip:
                        print(f"| {task} | {k} | {b} | {'yes' if labels else 'no'} | skipped | | |", flush=True)
                        continue
                    r = measure(task, k, b, labels, args.seconds)
                    print(f"| {task} | {k} | {b} | {'yes' if labels else 'no'} | "
                          f"{r['agent_steps_per_s']:,.0f} | {r['ms_per_step']:.2f} | {r['peak_rss_mib']:.0f} |",
                          flush=True)


if __name__ == "__main__":
    main()
