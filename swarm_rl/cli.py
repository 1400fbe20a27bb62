"""Command line: ``swarm-rl tasks``, ``train``, ``sweep``, ``evaluate``, ``render``, ``export`` and ``reproduce``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from swarm_rl import allocator, numerics


def _int_list(text: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one integer")
    return values


def _workers(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected 'auto' or an integer >= 1, got {text!r}")
    return value


def env_options(task: str, pairs: list[str]) -> dict:
    """``["eps=0.5", "horizon=300"]`` -> keyword arguments of the task's environment."""
    from swarm_rl.options import parse_pairs
    from swarm_rl.tasks import option_names

    allowed = option_names(task) - {"num_agents", "batch_size", "seed", "expert_labels", "device"}
    return parse_pairs(pairs, allowed=allowed, flag="--env", what=f"--env option for {task}")


def _task(name: str) -> str:
    from swarm_rl.tasks import get_task

    try:
        return get_task(name).name
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", type=_task, default="rendezvous",
                        help="a registered task (swarm-rl tasks lists them; default rendezvous)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the initial states")
    parser.add_argument("--env", action="append", default=[], metavar="NAME=VALUE",
                        help="environment parameter, e.g. --env horizon=300 (repeatable)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swarm-rl", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    ta = sub.add_parser("tasks", help="list the registered tasks, one name per line")
    ta.add_argument("--long", action="store_true", help="also each task's policies, sizes and summary")

    tr = sub.add_parser("train", help="imitate the centralized expert (DAgger, truncated BPTT), "
                        "or fine-tune with PPO (stage=finetune init=<checkpoint>|none)")
    tr.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                    help="config overrides, e.g. task=particle_assignment comm_size=2 seed=3 "
                         "(defaults: swarm_rl/configs/<task>.yaml)")
    tr.add_argument("--resume", action="store_true",
                    help="continue the run in logger.out_dir from its last checkpoint")
    tr.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    tr.add_argument("--schema", action="store_true",
                    help="print every config field with the value this run would get and its meaning, and exit")

    sw = sub.add_parser("sweep", help="train every run of a sweep config (e.g. seeds x message sizes x tasks) "
                        "in processes on this machine or as Ray tasks on a cluster; a rerun skips finished "
                        "runs and resumes interrupted ones")
    sw.add_argument("config", type=Path, help="sweep config (YAML with axes and optional base, overrides, name; "
                    "e.g. swarm_rl/configs/sweeps/comm_size.yaml)")
    sw.add_argument("--out", type=Path, help="folder of the run folders and summary.csv (default runs/<config name>)")
    sw.add_argument("--backend", choices=["local", "ray"], default="local",
                    help="local: a process pool on this machine (default); ray: one Ray task per run")
    sw.add_argument("--jobs", type=int, help="local backend: processes at once (default: all cores)")
    sw.add_argument("--address", help="ray backend: the cluster to join (default: RAY_ADDRESS, else a new "
                    "Ray on this machine)")
    sw.add_argument("--retries", type=int, default=3,
                    help="ray backend: times a run whose worker died is retried, resuming (default 3)")
    sw.add_argument("--dry-run", action="store_true", help="list each run's folder, state and overrides; train nothing")

    ev = sub.add_parser("evaluate", help="compare policies across swarm sizes")
    _common(ev)
    ev.add_argument("--policies", help="comma-separated policy names or checkpoint files, each optionally "
                    "behind the connectivity shield and/or the task's guard (shield:NAME, guard:NAME, "
                    "shield:guard:NAME) (default: the task's control laws, e.g. rendezvous "
                    "centralized,circumcenter,averaging)")
    ev.add_argument("--agents", type=_int_list, help="comma-separated K values "
                    "(default: the task's, e.g. 10,20,50,100; particle assignment 2,5,10,20)")
    ev.add_argument("--trials", type=int, default=25, help="episodes per policy and K")
    ev.add_argument("--out", type=Path, default=Path("outputs/evaluate"), help="output folder")
    ev.add_argument("--stochastic", action="store_true",
                    help="learned policies sample their actions (default: most likely action)")
    ev.add_argument("--fault", action="append", default=[], metavar="NAME=VALUE",
                    help="fault injection, e.g. --fault message_dropout=0.2 (repeatable): "
                         "message_dropout, message_noise, agent_failure, failure_step, "
                         "observation_noise, visibility; see swarm_rl.transforms.Faults")
    ev.add_argument("--hold-steps", type=int, default=0, metavar="N",
                    help="simulate N more steps after each trial's goal time and report whether "
                         "the goal held all along with the centroid within 0.5 d_lim (hold %%), "
                         "the goal alone (met %%) and the centroid drift; default 0 (none); "
                         "300 checks that a swarm stays met")
    ev.add_argument("--device", default="cpu",
                    help="torch device of the environments and learned policies: cpu (default), cuda, cuda:N")
    ev.add_argument("--workers", type=_workers, default="auto", metavar="N",
                    help="processes running the (policy, K) cells side by side, with results identical "
                         "to --workers 1 (default auto: every available core, one for a small evaluation)")
    ev.add_argument("--no-progress", action="store_true", help="hide the progress bar")

    rd = sub.add_parser("render", help="draw one episode as a GIF and a PNG of chosen frames")
    _common(rd)
    rd.add_argument("--policy", default="centralized", help="a policy name or checkpoint file, optionally "
                    "shield:, guard: or shield:guard: in front (default centralized)")
    rd.add_argument("--agents", type=int, default=20, help="K")
    rd.add_argument("--out", type=Path, default=Path("outputs/episode.gif"), help="GIF path")
    rd.add_argument("--frames", type=_int_list, help="steps drawn in the PNG (default: 4 spread over the episode)")
    rd.add_argument("--max-steps", type=int, default=None, help="steps to simulate (default: until done)")
    rd.add_argument("--fps", type=int, default=8)

    ex = sub.add_parser("export", help="export one agent's network, its connectivity shield and their metadata for a robot")
    ex.add_argument("checkpoint", type=Path, help="a learned checkpoint or policy file (.pt)")
    ex.add_argument("--out", type=Path, default=Path("agent.pt2"),
                    help="program file: .pt2 (torch.export), .pt (TorchScript) or .onnx; "
                         "the shield to <stem>.shield<suffix>, the metadata to <out>.json")
    ex.add_argument("--format", choices=["export", "torchscript", "onnx"],
                    help="default: from the suffix of --out")

    rp = sub.add_parser("reproduce", help="the paper's section 6 figures, tables and DIR/report.md")
    rp.add_argument("--out", type=Path, required=True, help="output folder DIR")
    rp.add_argument("--quick", action="store_true", help="tiny sizes (smoke test; numbers meaningless)")
    rp.add_argument("--sections", type=lambda t: [s for s in t.split(",") if s],
                    help="comma-separated sections to (re)run (default: all); the report is "
                         "rebuilt from every section found in DIR")
    rp.add_argument("--sweep-dir", type=Path, default=None,
                    help="folder of the communication sweep's policy files (default checkpoints/sweep)")
    rp.add_argument("--jobs", type=int, default=1,
                    help="processes that train missing sweep policies at once (default 1)")
    rp.add_argument("--task", type=_task, default=None,
                    help="also (or, without --sections, only) the table of this registered task: its expert, "
                         "baselines and the --policy files, in DIR/task_<NAME>/")
    rp.add_argument("--policy", action="append", default=[], metavar="LABEL=FILE",
                    help="a learned policy of the --task table, e.g. --policy learned=runs/x/policy.pt (repeatable)")
    rp.add_argument("--seed", type=int, default=1000, help="seed of the evaluation initial states")
    rp.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    rp.add_argument("--workers", type=_workers, default="auto", metavar="N",
                    help="processes running the evaluation cells side by side, with results identical "
                         "to --workers 1 (default auto: every available core)")
    rp.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    return parser


def _tasks(args) -> None:
    from swarm_rl.experts.policies import HOLD
    from swarm_rl.tasks import get_task, task_names

    for name in task_names():
        if not args.long:
            print(name)
            continue
        task = get_task(name)
        sizes = ",".join(map(str, task.agents))
        print(f"{name}\t{task.time_name}\tpolicies {','.join([*task.policies, HOLD])}\tK {sizes}\t{task.summary}")


def _train(args) -> None:
    from swarm_rl.trainers import train
    from swarm_rl.trainers.config import load_config

    cfg = load_config(args.overrides)
    if args.schema:
        from swarm_rl.trainers.schema import format_schema

        print(format_schema(cfg))
        return
    train(cfg, resume=args.resume, progress=not args.no_progress)


def _sweep(args) -> None:
    from swarm_rl.sweep import expand, load_sweep, run_sweep
    from swarm_rl.sweep.run import state

    if args.jobs is not None and args.backend != "local":
        raise ValueError("--jobs sets the local backend's processes; a Ray cluster runs as many as it has CPUs")
    if args.address is not None and args.backend != "ray":
        raise ValueError("--address needs --backend ray")
    out = (args.out or Path("runs") / args.config.stem).absolute()  # the same folder for every worker
    runs = expand(load_sweep(args.config), out)
    if args.dry_run:
        for run in runs:
            print(f"{run.name}\t{state(run)}\t{' '.join(run.overrides)}")
        return
    result = run_sweep(runs, out, backend=args.backend, jobs=args.jobs, address=args.address, retries=args.retries)
    if result["errors"]:
        name, error = next(iter(result["errors"].items()))
        raise ValueError(f"{len(result['errors'])} of {len(runs)} sweep runs failed (first: {name}: {error}); "
                         "the same command retries them")


def _evaluate(args) -> None:
    from swarm_rl.devices import check_device
    from swarm_rl.evaluation import evaluate, format_table, write_results
    from swarm_rl.transforms import Faults

    device = check_device(args.device, field="--device")
    faults = Faults.parse(args.fault) if args.fault else None
    from swarm_rl.tasks import get_task

    task = get_task(args.task)
    policies = [p for p in args.policies.split(",") if p] if args.policies else list(task.policies)
    agents = args.agents or list(task.agents)
    rows = evaluate(task=args.task, policies=policies, agents=agents, trials=args.trials,
                    seed=args.seed, env_kwargs=env_options(args.task, args.env),
                    deterministic=not args.stochastic, faults=faults, hold_steps=args.hold_steps,
                    device=device, workers=args.workers, progress=not args.no_progress)
    paths = write_results(rows, args.out)
    print(format_table(rows))
    print("wrote " + ", ".join(str(p) for p in paths.values()))


def _render(args) -> None:
    from swarm_rl.tasks import make_env
    from swarm_rl.evaluation import run_episodes
    from swarm_rl.evaluation.render import save_animation, save_frames
    from swarm_rl.evaluation.policies import policy_observation, resolve_policy

    options = env_options(args.task, args.env)
    env = make_env(args.task, num_agents=args.agents, batch_size=[1], seed=args.seed,
                   expert_labels=False, **policy_observation([args.policy], options), **options)
    policy = resolve_policy(args.policy, env)
    episodes = run_episodes(env, policy, max_steps=args.max_steps, record=True)
    frames = episodes.frames
    last = len(frames) - 1
    steps = args.frames or sorted({0, last // 3, 2 * last // 3, last})
    gif = save_animation(frames, args.out, env=env, fps=args.fps)
    png = save_frames(frames, steps, Path(args.out).with_suffix(".png"), env=env)
    t = episodes.times[0].item()
    outcome = f"goal reached at t = {t:.0f}" if t == t else f"goal not reached in {last} steps"
    print(f"{args.task} / {args.policy} / K = {args.agents}: {outcome}; wrote {gif}, {png}")


def _export(args) -> None:
    from swarm_rl.export import export_agent, shield_path

    program, meta = export_agent(args.checkpoint, args.out, format=args.format)
    print(f"wrote {program}, {shield_path(program)} (the connectivity shield), {meta}")


def _reproduce(args) -> None:
    from swarm_rl.reproduce import Settings, reproduce

    if args.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {args.jobs}")
    settings = Settings(quick=args.quick, progress=not args.no_progress, seed=args.seed, jobs=args.jobs,
                        workers=args.workers,
                        command="swarm-rl " + " ".join(sys.argv[1:] if args.argv is None else args.argv))
    if args.sweep_dir is not None:
        settings.sweep_dir = args.sweep_dir
    settings.task = args.task
    for item in args.policy:
        label, sep, path = item.partition("=")
        if not sep or not label or not path:
            raise ValueError(f"--policy must look like LABEL=FILE, got {item!r}")
        if label in settings.policies:
            raise ValueError(f"--policy label {label!r} given twice")
        settings.policies[label] = Path(path)
    print(f"wrote {reproduce(args.out, sections=args.sections, settings=settings)}")


def main(argv: list[str] | None = None) -> int:
    numerics.pin()  # before torch's first kernel (swarm_rl/numerics.py)
    allocator.keep_freed_memory()  # before the first large tensor (swarm_rl/allocator.py)
    args = build_parser().parse_args(argv)
    args.argv = argv
    if getattr(args, "threads", 1) < 1:
        print("swarm-rl: error: --threads must be >= 1", file=sys.stderr)
        return 2
    torch.set_num_threads(getattr(args, "threads", 1))
    try:
        commands = {"tasks": _tasks, "train": _train, "sweep": _sweep, "evaluate": _evaluate, "render": _render, "export": _export,
                    "reproduce": _reproduce}
        commands[args.command](args)
    except ValueError as error:
        print(f"swarm-rl: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
