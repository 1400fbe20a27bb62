"""Run reproduce sections and (re)write the report."""

from __future__ import annotations

import os
import platform
import time
from datetime import datetime, timezone
from pathlib import Path

import torch

from swarm_rl.reproduce.common import Settings, write_section


def machine() -> dict:
    """CPU model, cores, torch threads and library versions of this run."""
    from swarm_rl.io.checkpoint import library_versions

    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu)
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "torch_threads": torch.get_num_threads(),
            "platform": platform.platform(), **library_versions()}


def reproduce(out_dir: str | Path, *, sections: list[str] | None = None, settings: Settings | None = None,
              log=print) -> Path:
    """Run ``sections`` (default: all, in registry order) into ``out_dir``, then write
    ``out_dir/report.md`` from every section file found there."""
    from swarm_rl.reproduce import SECTIONS, task_table
    from swarm_rl.reproduce.report import write_report

    settings = settings or Settings()
    if settings.policies and settings.task is None:
        raise ValueError("--policy needs --task (the task whose table they join)")
    modules = dict(SECTIONS)
    names = list(SECTIONS) if sections is None else list(sections)
    if settings.task is not None:  # the task's table: alone, or after the named sections
        table = task_table.section_name(settings.task)
        modules[table] = task_table
        names = [table] if sections is None else [*names, table]
    unknown = [n for n in names if n not in modules]
    if unknown:
        raise ValueError(f"unknown reproduce section(s) {unknown}; choose from {list(modules)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in names:
        t0 = time.perf_counter()
        data = modules[name].run(out_dir, settings)
        data.update(quick=settings.quick, command=settings.command, machine=machine(),
                    finished=datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
        write_section(out_dir, name, data)
        log(f"reproduce: {name} done in {time.perf_counter() - t0:.0f} s")
    return write_report(out_dir)
