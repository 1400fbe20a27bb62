"""Environment throughput: agent-steps per second with random actions, one thread.

Every (task, K, B, labels, layout) configuration runs in a fresh process so that its peak
resident memory is its own. The loop is the collector's: ``step_and_maybe_reset``. The
dense and the sparse neighbour layout (env option ``neighbours``) of one configuration run
one after the other, and ``sparse/dense`` is the ratio of their agent-steps per second.
``CPU ms/step`` is the process's CPU time per step (``time.process_time``): on a shared
machine it moves less with the load than the wall time does.

    python benchmarks/env_throughput.py                      # the full grid, both layouts
    python benchmarks/env_throughput.py --agents 10 --batch 1024 --tasks rendezvous
    python benchmarks/env_throughput.py --scaling            # K = 10 .. 10,000, no labels
    python benchmarks/env_throughput.py --device cuda        # on a GPU (synchronised clock, peak GPU memory)
    python benchmarks/env_throughput.py --tasks rendezvous --agents 100000 --batch 1 \
        --neighbours sparse --labels no --closer 1,0.5,0.25 --json out.json

``--closer F`` times the steps of a swarm that has closed in: the start drawn by the reset,
shrunk about its centroid by ``F`` (so ``1 / F^2`` times the density and the degree), set
with ``reset(set_state=True)``; the random actions then spread it out again slowly.
``--malloc keep,system`` runs each configuration with the allocator the CLI sets up
(:mod:`swarm_rl.allocator`: freed memory kept for the next step) and with the C library's
own, and ``keep/system`` is the ratio of their agent-steps per second.
``--json`` writes every row with the machine.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import resource
import time
from queue import Empty

import results_file


SCALING_AGENTS = [10, 100, 1000, 3000, 10000]


def _measure(task: str, k: int, b: int, labels: bool, layout: str, seconds: float, device: str,
             cold_expert: bool, queue, closer: float = 1.0, malloc: str = "keep") -> None:
    from swarm_rl import allocator

    if malloc == "keep":  # before the first large tensor, as the CLI does
        allocator.keep_freed_memory()
    import torch

    torch.set_num_threads(1)
    from swarm_rl import keys
    from swarm_rl.tasks import make_env

    cuda = device.startswith("cuda")
    sync = torch.cuda.synchronize if cuda else (lambda: None)
    env = make_env(task, num_agents=k, batch_size=[b], seed=0, expert_labels=labels, neighbours=layout,
                   device=device)
    if cold_expert:  # the expert as it was before its warm start: one cold solve per swarm and step
        from swarm_rl.tasks.particle_assignment import assignment_expert

        env._expert_entries = lambda state, failed, previous, graph: {
            keys.EXPERT_ACTION: assignment_expert(state["positions"], state["targets"], env.action_centres)}
    gen = torch.Generator(device=device).manual_seed(0)
    start = time.perf_counter()
    td = env.reset()
    sync()
    reset_s = time.perf_counter() - start
    if closer != 1.0:  # a swarm that has closed in: the start shrunk about its centroid
        state = td[keys.STATE].clone()
        centre = state["positions"].mean(-2, keepdim=True)
        state["positions"] = centre + closer * (state["positions"] - centre)
        td = env.reset(td.empty().set(keys.STATE, state), set_state=True)

    def step(td):
        td.set(keys.ACTION, torch.randint(env.num_bins, (b, k), generator=gen, device=device))
        _, td = env.step_and_maybe_reset(td)
        return td

    for _ in range(3):  # warm-up
        td = step(td)
    steps, start, cpu_start = 0, time.perf_counter(), time.process_time()
    while (elapsed := time.perf_counter() - start) < seconds or steps < 5:
        td = step(td)
        steps += 1
        sync()
    cpu_ms = 1e3 * (time.process_time() - cpu_start) / steps
    peak_mib = (torch.cuda.max_memory_allocated() if cuda
                else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024) / 2**20
    degree = td[keys.AGENTS][env.graph_key[-1]].shape[-1] if env.sparse else k - 1
    queue.put({"list_width": degree, "steps_per_s": steps / elapsed, "agent_steps_per_s": steps * k * b / elapsed,
               "ms_per_step": 1e3 * elapsed / steps, "peak_mib": peak_mib, "reset_s": reset_s,
               "cpu_ms_per_step": cpu_ms})


def measure(task: str, k: int, b: int, labels: bool, seconds: float, *, layout: str = "auto", device: str = "cpu",
            cold_expert: bool = False, closer: float = 1.0, malloc: str = "keep") -> dict:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_measure,
                       args=(task, k, b, labels, layout, seconds, device, cold_expert, queue, closer, malloc))
    proc.start()
    while True:  # a child that dies (an error, out of memory) ends the wait with its exit code
        try:
            result = queue.get(timeout=5)
            break
        except Empty:
            if not proc.is_alive():
                raise RuntimeError(f"{task} K={k} B={b} {layout}: the measuring process exited "
                                   f"with code {proc.exitcode}") from None
    proc.join()
    return result


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", default="rendezvous,particle_assignment")
    parser.add_argument("--agents", type=_ints, help="K values (default 10,100,1000; --scaling: 10 .. 10,000)")
    parser.add_argument("--batch", type=_ints, help="B values (default 1,32,1024; --scaling: 1,32)")
    parser.add_argument("--seconds", type=float, default=2.0, help="timed duration per configuration")
    parser.add_argument("--max-pairs", type=float, default=4e7,
                        help="skip dense configurations with more than this many agent pairs (B K^2)")
    parser.add_argument("--max-label-agents", type=int, default=200_000,
                        help="skip labelled particle-assignment runs with more agents (B K) than this")
    parser.add_argument("--neighbours", default="dense,sparse",
                        help="comma-separated layouts (env option neighbours): dense, sparse, auto")
    parser.add_argument("--labels", choices=["no", "yes", "both"],
                        help="with or without the expert's labels (default both; --scaling: no)")
    parser.add_argument("--scaling", action="store_true",
                        help=f"the scaling grid: K = {SCALING_AGENTS}, B = 1 and 32, no labels")
    parser.add_argument("--device", default="cpu", help="torch device of the env (cpu, cuda, cuda:N)")
    parser.add_argument("--closer", type=lambda text: [float(v) for v in text.split(",")], default=[1.0],
                        help="comma-separated shrink factors of the start (1: the start itself; 0.5: a swarm "
                             "closed in to 4x the density)")
    parser.add_argument("--malloc", default="keep",
                        help="comma-separated allocators: keep (the CLI's, swarm_rl.allocator), system (the C library's)")
    parser.add_argument("--json", help="also write every row to this JSON file")
    args = parser.parse_args()
    if args.agents is None:
        args.agents = SCALING_AGENTS if args.scaling else [10, 100, 1000]
    if args.batch is None:
        args.batch = [1, 32] if args.scaling else [1, 32, 1024]
    if args.labels is None:
        args.labels = "no" if args.scaling else "both"
    layouts = args.neighbours.split(",")
    mallocs = args.malloc.split(",")
    if not set(mallocs) <= {"keep", "system"}:
        parser.error(f"--malloc takes keep and system, got {args.malloc!r}")
    label_options = {"no": (False,), "yes": (True,), "both": (False, True)}[args.labels]

    about = {**results_file.machine(), "device": args.device, "torch_threads": 1}
    print(f"machine: {about['cpu']}, {about['cores']} cores, python {about['python']}, 1 torch thread, "
          f"device {args.device}, load {about['load_start']}")
    print("| task | K | B | expert labels | neighbours | closer | list width | agent-steps/s | ms/step | CPU ms/step "
          f"| reset s | peak {'GPU' if args.device.startswith('cuda') else 'RSS'} MiB | malloc | sparse/dense "
          "| keep/system |")
    print("|---|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|")
    rows = []
    for task in args.tasks.split(","):
        for k in args.agents:
            for b in args.batch:
                for labels, closer in ((lab, c) for lab in label_options for c in args.closer):
                    rate = {}
                    for layout, malloc in ((lay, m) for lay in layouts for m in mallocs):
                        row = f"| {task} | {k} | {b} | {'yes' if labels else 'no'} | {layout} | {closer:g} |"
                        skip = (layout == "dense" and b * k * k > args.max_pairs) or (
                            labels and task == "particle_assignment" and (b * k > args.max_label_agents or k >= 1000 and b > 1)
                        )
                        if skip:
                            print(f"{row} skipped | | | | | | {malloc} | | |", flush=True)
                            continue
                        r = measure(task, k, b, labels, args.seconds, layout=layout, device=args.device,
                                    closer=closer, malloc=malloc)
                        rate[layout, malloc] = r["agent_steps_per_s"]
                        dense = rate.get(("dense", malloc)) if layout == "sparse" else None
                        both = (layout, "keep") in rate and (layout, "system") in rate
                        keep_over_system = rate[layout, "keep"] / rate[layout, "system"] if both else None
                        print(f"{row} {r['list_width']} | {r['agent_steps_per_s']:,.0f} | {r['ms_per_step']:.2f} | "
                              f"{r['cpu_ms_per_step']:.2f} | {r['reset_s']:.2f} | {r['peak_mib']:.0f} | {malloc} | "
                              f"{'' if dense is None else f'{rate[layout, malloc] / dense:.2f}'} | "
                              f"{'' if keep_over_system is None else f'{keep_over_system:.2f}'} |", flush=True)
                        rows.append({"task": task, "K": k, "B": b, "labels": labels, "neighbours": layout,
                                     "closer": closer, "malloc": malloc, **r})
    results_file.write(args.json, rows, about, seconds=args.seconds, command=" ".join(sys.argv[1:]))


if __name__ == "__main__":
    main()
