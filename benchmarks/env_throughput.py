"""Environment throughput: agent-steps per second with random actions, one thread.

Every (task, K, B, labels) configuration runs in a fresh process so that its peak
resident memory is its own. The loop is the collector's: ``step_and_maybe_reset``.
With ``--device cuda`` the env and the random actions live on the GPU, the clock waits
for the GPU (``torch.cuda.synchronize``) and the memory column is the GPU's peak
allocation (the experts' SEC runs on the GPU; the bottleneck assignment goes through
SciPy on the CPU and back).

    python benchmarks/env_throughput.py                      # the full grid
    python benchmarks/env_throughput.py --agents 10 --batch 1024 --tasks rendezvous
    python benchmarks/env_throughput.py --device cuda        # the same grid on a GPU
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import platform
import resource
import time


def _measure(task: str, k: int, b: int, labels: bool, seconds: float, device: str, queue, cold_expert: bool = False) -> None:
    import torch

    torch.set_num_threads(1)
    from swarm_rl import keys
    from swarm_rl.envs import make_env

    cuda = device.startswith("cuda")
    sync = torch.cuda.synchronize if cuda else (lambda: None)
    env = make_env(task, num_agents=k, batch_size=[b], seed=0, expert_labels=labels, device=device)
    if cold_expert:  # the expert as it was before its warm start: one cold solve per swarm and step
        from swarm_rl.experts.laws import assignment_expert

        env._expert_entries = lambda state, failed, previous: {
            keys.EXPERT_ACTION: assignment_expert(state["positions"], state["targets"], env.action_centres)}
    gen = torch.Generator(device=device).manual_seed(0)
    td = env.reset()

    def step(td):
        td.set(keys.ACTION, torch.randint(env.num_bins, (b, k), generator=gen, device=device))
        _, td = env.step_and_maybe_reset(td)
        return td

    for _ in range(3):  # warm-up
        td = step(td)
    sync()
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds or steps < 5:
        td = step(td)
        steps += 1
        sync()
    peak_mib = (torch.cuda.max_memory_allocated() if cuda
                else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024) / 2**20
    queue.put({"steps_per_s": steps / elapsed, "agent_steps_per_s": steps * k * b / elapsed,
               "ms_per_step": 1e3 * elapsed / steps, "peak_mib": peak_mib})


def measure(task: str, k: int, b: int, labels: bool, seconds: float, device: str = "cpu",
            cold_expert: bool = False) -> dict:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_measure, args=(task, k, b, labels, seconds, device, queue, cold_expert))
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
    parser.add_argument("--device", default="cpu", help="torch device of the env: cpu (default), cuda, cuda:N")
    args = parser.parse_args()

    import torch

    from swarm_rl.devices import check_device
    from swarm_rl.numerics import cpu_model

    try:
        device = check_device(args.device, field="--device")
    except ValueError as error:
        parser.error(str(error))
    gpu = f", GPU {torch.cuda.get_device_name(device)}" if device.type == "cuda" else ""
    print(f"machine: {platform.machine()}, {cpu_model()}{gpu}, python {platform.python_version()}, "
          f"torch {torch.__version__}, device {device}, 1 torch thread")
    memory = "peak GPU MiB" if device.type == "cuda" else "peak RSS MiB"
    print(f"| task | K | B | expert labels | agent-steps/s | ms/step | {memory} |")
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
                    r = measure(task, k, b, labels, args.seconds, str(device))
                    print(f"| {task} | {k} | {b} | {'yes' if labels else 'no'} | "
                          f"{r['agent_steps_per_s']:,.0f} | {r['ms_per_step']:.2f} | {r['peak_mib']:.0f} |",
                          flush=True)


if __name__ == "__main__":
    main()
