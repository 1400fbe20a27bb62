"""Opening a checkpoint never runs its code, and every bad file is a one-line error naming it."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from swarm_rl import numerics
from swarm_rl.cli import main
from swarm_rl.core.records import BinGeometry
from swarm_rl.io import checkpoint as ckpt
from swarm_rl.trainers.config import load_config
from swarm_rl.trainers.dagger import train

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "checkpoints" / "rendezvous_n25.pt"


class _Payload:
    """Pickles into a call of ``os.system`` (what a malicious checkpoint would do)."""

    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return os.system, (self.command,)


def _evil_file(tmp_path: Path) -> tuple[Path, Path]:
    witness = tmp_path / "payload-ran"
    path = tmp_path / "evil.pt"
    torch.save({"format": _Payload(f"touch {witness}")}, path)
    return path, witness


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_a_code_running_pickle_is_refused_and_its_payload_does_not_run(tmp_path):
    path, witness = _evil_file(tmp_path)
    with pytest.raises(ValueError, match="asks for posix.system|asks for os.system|asks for nt.system"):
        ckpt.load(path)
    assert not witness.exists()


def test_evaluate_on_a_code_running_pickle_exits_with_one_line_and_runs_nothing(tmp_path, capsys):
    path, witness = _evil_file(tmp_path)
    assert main(["evaluate", "--policies", str(path), "--agents", "4", "--trials", "1",
                 "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = _one_line_error(capsys)
    assert str(path) in err and "refused" in err
    assert not witness.exists()


@pytest.mark.parametrize("fraction", [0.0, 0.01, 0.1, 0.5, 0.9, 0.999])
def test_a_truncated_checkpoint_is_a_clear_error(tmp_path, fraction, capsys):
    data = SHIPPED.read_bytes()
    path = tmp_path / "cut.pt"
    path.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(ValueError, match="truncated, or not a torch file"):
        ckpt.load(path)
    assert main(["evaluate", "--policies", str(path), "--agents", "4", "--trials", "1",
                 "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    assert str(path) in _one_line_error(capsys)


@pytest.mark.slow
def test_a_truncated_training_checkpoint_cannot_be_resumed_and_says_so(tmp_path):
    cfg = load_config(["env.num_agents=3", "env.num_envs=2", "env.params={horizon: 40}",
                       "collector.steps_per_batch=6", "loss.segment_length=3", "buffer.updates=4",
                       "model.hidden=[8]", "comm_size=2", "eval.interval=0", "eval.final_agents=[3]",
                       "eval.final_trials=1", "eval.baselines=[]", "logger.backend=none", "train.iterations=2",
                       "collector.workers=1", "collector.prefetch=false",
                       f"logger.out_dir={tmp_path}"])
    train(cfg, progress=False)
    path = tmp_path / "checkpoint.pt"
    for cut in (100, path.stat().st_size // 2, path.stat().st_size - 10):
        data = path.read_bytes()
        (tmp_path / "cut.pt").write_bytes(data[:cut])
        with pytest.raises(ValueError, match="cut.pt"):
            ckpt.load(tmp_path / "cut.pt")


@pytest.mark.parametrize("field, value, message", [
    ("state_dict", [1, 2], "field 'state_dict' must be dict, got list"),
    ("state_dict", {"mlp.0.weight": [0.0]}, "must map parameter names to tensors, got list"),
    ("task", 3, "field 'task' must be str, got int"),
    ("net", "big", "field 'net' must be dict, got str"),
    ("iteration", 1.5, "field 'iteration' must be int, got float"),
])
def test_a_field_of_the_wrong_type_is_named(tmp_path, field, value, message):
    payload = ckpt.load(SHIPPED)
    payload[field] = value
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match=message):
        ckpt.load(tmp_path / "bad.pt")


def test_a_network_that_does_not_fit_its_weights_is_a_clear_error(tmp_path):
    payload = ckpt.load(SHIPPED)
    with pytest.raises(ValueError, match="'net' does not describe a network"):
        ckpt.build_net({**payload, "net": {**payload["net"], "wings": 2}})
    with pytest.raises(ValueError, match="'net' and 'state_dict' disagree"):
        ckpt.build_net({**payload, "net": {**payload["net"], "hidden": [7, 7]}})


@pytest.mark.parametrize("content, message", [
    (b"", "truncated, or not a torch file"),
    (b"hello, robots\n", "truncated, or not a torch file"),
    ([1, 2, 3], "no 'format' field"),
    ({"format": "other/1"}, "no 'format' field"),
    ({"format": "swarm-rl/99"}, "newer swarm-rl"),
    ({"format": "swarm-rl/x"}, "which no swarm-rl wrote"),
])
def test_what_is_not_a_readable_checkpoint_is_named(tmp_path, content, message):
    path = tmp_path / "x.pt"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        torch.save(content, path)
    with pytest.raises(ValueError, match=message) as error:
        ckpt.load(path)
    assert str(path) in str(error.value) and "\n" not in str(error.value)


def test_every_shipped_checkpoint_loads_as_plain_data():
    files = sorted((ROOT / "checkpoints").rglob("*.pt"))
    assert len(files) >= 6
    for path in files:
        assert torch.load(path, weights_only=True)["format"] in ckpt.READABLE
        ckpt.build_net(ckpt.load(path, require=ckpt.POLICY_FIELDS))


def test_a_format_1_training_checkpoint_is_not_resumed(tmp_path):
    state = {**ckpt.load(SHIPPED), "format": "swarm-rl/1"}
    net = ckpt.build_net(state)
    with pytest.raises(ValueError, match="cannot resume a swarm-rl/1 training checkpoint"):
        ckpt.check_resumable(state, net, task="rendezvous", num_bins=net.num_bins, obs_dim=net.obs_dim)


def test_pin_keeps_the_users_choice_and_can_be_switched_off(monkeypatch):
    monkeypatch.setenv("MKL_CBWR", "COMPATIBLE")
    monkeypatch.delenv("ATEN_CPU_CAPABILITY", raising=False)
    monkeypatch.delenv("SWARM_RL_NUMERICS", raising=False)
    chosen = numerics.pin()
    assert os.environ["MKL_CBWR"] == "COMPATIBLE" and "MKL_CBWR" not in chosen
    if chosen:  # x86-64
        assert os.environ["ATEN_CPU_CAPABILITY"] == "avx2"
    monkeypatch.delenv("ATEN_CPU_CAPABILITY", raising=False)
    monkeypatch.setenv("SWARM_RL_NUMERICS", "native")
    assert numerics.pin() == {} and "ATEN_CPU_CAPABILITY" not in os.environ
    assert set(numerics.describe()) == {"cpu", "aten_cpu_capability", "mkl_cbwr", "threads"}


@pytest.mark.slow
def test_the_cli_pins_the_kernels_before_torch_runs_any_and_records_them(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("ATEN_CPU_CAPABILITY", "MKL_CBWR", "SWARM_RL_NUMERICS")}
    native = subprocess.run([sys.executable, "-c", "import torch; print(torch.backends.cpu.get_cpu_capability())"],
                            env=env, capture_output=True, text=True, check=True).stdout.strip()
    subprocess.run([sys.executable, "-m", "swarm_rl.cli", "train", "--no-progress", "env.num_agents=3",
                    "env.num_envs=2", "env.params={horizon: 40}", "collector.steps_per_batch=6",
                    "loss.segment_length=3", "buffer.updates=4", "model.hidden=[8]", "comm_size=2", "eval.interval=0",
                    "eval.final_agents=[3]", "eval.final_trials=1", "eval.baselines=[]", "logger.backend=none",
                    "train.iterations=1", "collector.workers=1", "collector.prefetch=false", "curriculum=[]",
                    f"logger.out_dir={tmp_path}"],
                   env=env, capture_output=True, check=True)
    recorded = ckpt.load(tmp_path / "policy.pt")["numerics"]
    if native in ("AVX2", "AVX512"):
        assert recorded["aten_cpu_capability"] == "AVX2" and recorded["mkl_cbwr"] == "AVX2"
    assert recorded["threads"] == "1" and recorded["cpu"]


def test_a_folder_or_an_unreadable_file_is_named(tmp_path):
    with pytest.raises(ValueError, match="is a folder, not a file"):
        ckpt.load(tmp_path)
    with pytest.raises(ValueError, match="does not exist"):
        ckpt.load(tmp_path / "missing.pt")
    if os.geteuid() != 0:  # root reads any file
        locked = tmp_path / "locked.pt"
        locked.write_bytes(SHIPPED.read_bytes())
        locked.chmod(0)
        with pytest.raises(ValueError, match="permission denied"):
            ckpt.load(locked)


def test_a_policy_in_an_env_of_another_bin_geometry_is_a_clear_error(capsys, tmp_path):
    args = ["evaluate", "--policies", str(SHIPPED), "--agents", "4", "--trials", "1", "--workers", "1",
            "--out", str(tmp_path), "--no-progress"]
    assert main([*args, "--env", "r_in=0.3"]) == 2
    err = _one_line_error(capsys)
    assert "BinGeometry(d_lim=1.0, r_in=0.2, num_sectors=8)" in err and "r_in=0.3" in err


def test_a_checkpoint_with_a_bad_geometry_is_named(tmp_path):
    payload = ckpt.load(SHIPPED)
    payload["env_params"] = {**payload["env_params"], "r_in": 2.0}
    with pytest.raises(ValueError, match=r"checkpoint env_params: r_in must lie in \(0, d_lim\)"):
        ckpt.check_compatible(payload, task="rendezvous", num_bins=9, obs_dim=payload["net"]["obs_dim"],
                              geometry=BinGeometry())
