"""Which kernel choices change a training: the same short run under several CPU settings.

Each setting runs ``--batches`` batches of the default rendezvous training (no evaluation)
in a fresh process with the given environment variables, and prints a hash of the
trained weights. Equal hashes: the setting does not change the numbers on this machine;
different hashes: it does, so two machines that differ in it train different policies.

    python benchmarks/numerics_probe.py                 # 20 batches, every setting
    python benchmarks/numerics_probe.py --batches 5
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import time

SETTINGS = {  # name -> environment variables (the pinned run is what the CLI does)
    "native": {"SWARM_RL_NUMERICS": "native"},
    "native, again": {"SWARM_RL_NUMERICS": "native"},
    "pinned (CLI default)": {},
    "ATen scalar kernels": {"SWARM_RL_NUMERICS": "native", "ATEN_CPU_CAPABILITY": "default"},
    "MKL COMPATIBLE path": {"SWARM_RL_NUMERICS": "native", "MKL_CBWR": "COMPATIBLE"},
    "MKL AVX2 path": {"SWARM_RL_NUMERICS": "native", "MKL_CBWR": "AVX2"},
    "oneDNN SSE4.1 only": {"SWARM_RL_NUMERICS": "native", "ONEDNN_MAX_CPU_ISA": "SSE41"},
}
KNOBS = ("ATEN_CPU_CAPABILITY", "MKL_CBWR", "ONEDNN_MAX_CPU_ISA", "SWARM_RL_NUMERICS")


def _child(batches: int) -> None:
    from swarm_rl import numerics

    numerics.pin()
    import tempfile

    import torch

    from swarm_rl.trainers.config import load_config
    from swarm_rl.trainers.dagger import train

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as out:
        cfg = load_config([f"train.iterations={batches}", "eval.interval=0", "eval.final_agents=[10]",
                           "eval.final_trials=1", "eval.baselines=[]", "logger.backend=none",
                           f"logger.out_dir={out}", "logger.checkpoint_interval=100000"])
        net = train(cfg, progress=False)["net"]
    digest = hashlib.sha256(b"".join(v.detach().numpy().tobytes() for v in net.state_dict().values()))
    print(digest.hexdigest()[:16], torch.backends.cpu.get_cpu_capability(), os.environ.get("MKL_CBWR", "unset"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, default=20)
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return _child(args.batches)
    from swarm_rl.numerics import cpu_model

    print(f"{cpu_model()}; {args.batches} batches of the default rendezvous training per setting\n")
    print("| setting | weights hash | ATen kernels | MKL_CBWR | wall s |\n|---|---|---|---|---:|")
    base = {k: v for k, v in os.environ.items() if k not in KNOBS}
    for name, extra in SETTINGS.items():
        start = time.perf_counter()
        out = subprocess.run([sys.executable, __file__, "--child", "--batches", str(args.batches)],
                             env={**base, **extra}, capture_output=True, text=True, check=True)
        digest, capability, mkl = out.stdout.split()[-3:]
        print(f"| {name} | `{digest}` | {capability} | {mkl} | {time.perf_counter() - start:.1f} |")


if __name__ == "__main__":
    main()
