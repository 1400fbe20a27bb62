"""The allocator settings keep a step's freed memory for the next step (glibc only)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from swarm_rl import allocator

glibc = pytest.mark.skipif(allocator._glibc() is None, reason="mallopt is glibc's")

# A block of 24 MiB allocated, touched and freed, then one of 20 MiB, straight through the C
# library's malloc before anything else is allocated: the minor page faults of the second,
# and the variables a spawned child sees. glibc's own thresholds map the first block and
# unmap it at free, so the second faults all of its pages in afresh; kept, the second fits in
# the first's freed memory.
_PROBE = """
import ctypes, json, multiprocessing as mp, os, resource
from swarm_rl import allocator


def child_variables(queue):
    queue.put({name: os.environ.get(name) for name in allocator.VARIABLES})


def touched_and_freed(libc, size):
    libc.malloc.restype = ctypes.c_void_p
    block = libc.malloc(size)
    ctypes.memset(block, 1, size)
    libc.free(ctypes.c_void_p(block))


if __name__ == "__main__":
    kept = allocator.keep_freed_memory()
    libc = ctypes.CDLL(None)
    touched_and_freed(libc, 24 << 20)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    touched_and_freed(libc, 20 << 20)
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    spawn = mp.get_context("spawn")
    queue = spawn.Queue()
    proc = spawn.Process(target=child_variables, args=(queue,))
    proc.start()
    child = queue.get(timeout=120)
    proc.join()
    print(json.dumps({"kept": kept, "faults": faults, "child": child}))
"""


def _probe(tmp_path, **environment) -> dict:
    script = tmp_path / "probe.py"
    script.write_text(_PROBE)
    env = {name: value for name, value in os.environ.items()
           if name not in allocator.VARIABLES and name != "SWARM_RL_MALLOC"}
    out = subprocess.run([sys.executable, str(script)], env={**env, **environment}, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@glibc
def test_kept_memory_spares_a_reused_block_its_page_faults_and_reaches_child_processes(tmp_path):
    kept, system = _probe(tmp_path), _probe(tmp_path, SWARM_RL_MALLOC="system")
    assert kept["kept"] and not system["kept"]
    assert kept["child"] == {name: str(value) for name, value in allocator.VARIABLES.items()}
    assert system["child"] == {name: None for name in allocator.VARIABLES}
    pages = (20 << 20) // os.sysconf("SC_PAGE_SIZE")
    assert kept["faults"] < pages // 20 and system["faults"] > pages // 2, (kept, system)


def test_the_users_choice_is_left_alone(monkeypatch):
    for name in (*allocator.VARIABLES, "SWARM_RL_MALLOC"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("SWARM_RL_MALLOC", "system")
    assert allocator.keep_freed_memory() is False
    assert not set(allocator.VARIABLES) & set(os.environ)
    monkeypatch.delenv("SWARM_RL_MALLOC")
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "0")
    assert allocator.keep_freed_memory() is False
    assert os.environ["MALLOC_TRIM_THRESHOLD_"] == "0" and "MALLOC_MMAP_THRESHOLD_" not in os.environ


def test_other_platforms_are_left_alone(monkeypatch):
    for name in (*allocator.VARIABLES, "SWARM_RL_MALLOC"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(allocator.sys, "platform", "darwin")
    assert allocator.keep_freed_memory() is False
    assert not set(allocator.VARIABLES) & set(os.environ)
