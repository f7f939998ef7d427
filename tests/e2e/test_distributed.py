"""A real two-"node" launch on 127.0.0.1: machine_rank 0 and 1, one CPU process each, joined over gloo.

``python -m autodrive_p3.launch --nodes-here`` starts one ``accelerate launch`` per machine rank, as two nodes'
jobs would (infra/slurm, infra/prefect). DDP, DeepSpeed ZeRO-2 and ZeRO-3 (the CPU accelerator, gloo) run the SFT
stage and then a GRPO stage from its model. The published SFT model must match a single-process run of the same
global batch: the two runs see the same samples in the same order and log the same losses; the weights differ
only where Adam's first steps divide a near-zero gradient by its near-zero norm (a summation-order difference
becomes a different step there), so the test allows up to one learning-rate step on at most 1 % of the weights.
The model is written once (one MLflow run per stage, one folder, no ``.tmp`` left), without a pickle. A rank killed
mid-run fails the launch; the rerun resumes from the last checkpoint.

Tiers: the ZeRO-3 launch (DeepSpeed, two ranks, SFT then GRPO) is in the default tier, so CI runs a real two-node
launch on every change (about 2-3 minutes on 2 cores); DDP, ZeRO-2 and the kill-and-resume case are also ``slow``
(``make test-distributed`` runs them all).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import mlflow
import pytest
import yaml

from autodrive_p3.config import load_params
from autodrive_p3.data.store import write_samples
from autodrive_p3.policy.tiny import save_tiny
from tests.factories import make_samples

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.distributed]
SLOW = pytest.mark.slow
PICKLES = (".bin", ".pt", ".pth", ".pkl", ".pickle")


def _params(root: Path, sft_batch: int, sft_steps: int = 2) -> None:
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    raw["common"].update(data_dir="data", models_dir="models", reports_dir="reports")
    raw["sft"].update(sources=["nuscenes"], register=False)
    raw["sft"]["text_warmup"]["steps"] = 0  # multi-process runs have none
    raw["sft"]["trainer"].update(max_steps=sft_steps, per_device_train_batch_size=sft_batch, save_steps=1)
    raw["grpo"].update(sources=["nuscenes"], eval_samples=1)
    raw["grpo"]["trainer"].update(
        max_steps=2, max_completion_length=8, num_generations=2, per_device_train_batch_size=2
    )
    (root / "params.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    samples = make_samples(root, "nuscenes", 4) + make_samples(root, "nuscenes", 2, split="test")
    write_samples(samples, root / "data/p3/nuscenes/samples.parquet")
    tiny = load_params(ROOT / "params.yaml").model.tiny
    save_tiny(root / "models/base", [s.command for s in samples] * 5, tiny, seed=0)
    return root


def _workdir(base: Path, dst: Path, sft_batch: int, sft_steps: int = 2) -> Path:
    subprocess.run(["cp", "-r", f"{base}/data", f"{base}/models", str(dst)], check=True)
    (dst / "infra").symlink_to(ROOT / "infra")
    _params(dst, sft_batch, sft_steps)
    return dst


def _env(root: Path, nodes: int, config: str = "", port: int = 29650) -> dict[str, str]:
    env = {
        **os.environ,
        "PYTHONPATH": str(ROOT),
        "OMP_NUM_THREADS": "1",
        "MLFLOW_TRACKING_URI": f"sqlite:///{root}/mlflow.db",
        "P3_NUM_MACHINES": str(nodes),
        "P3_NUM_PROCESSES": str(nodes),
        "P3_MAIN_PROCESS_PORT": str(port),
        "P3_CONFIG": config,
        "P3_NODES_HERE": "1",
    }
    return env


def _launch(root: Path, env: dict, *stage: str, timeout: int = 500) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "autodrive_p3.launch", *stage], cwd=root, env=env, capture_output=True, text=True,
        timeout=timeout,
    )  # fmt: skip


def _weights(folder: Path) -> dict:
    from autodrive_p3.policy.model import load_policy

    return load_policy(folder)[0].state_dict()


def _published_once(root: Path, folder: Path, run_name: str) -> None:
    assert (folder / "model.safetensors").is_file()
    assert not [p.name for p in folder.iterdir() if p.suffix in PICKLES]  # no training_args.bin
    assert not list(folder.parent.glob(f".{folder.name}.tmp"))
    client = mlflow.MlflowClient(f"sqlite:///{root}/mlflow.db")
    exp = client.get_experiment_by_name(yaml.safe_load((root / "params.yaml").read_text())["tracking"]["experiment"])
    runs = client.search_runs([exp.experiment_id], f"attributes.run_name = '{run_name}'")
    assert len(runs) == 1, [r.info.run_name for r in runs]  # rank 0 alone tracks and publishes


@pytest.fixture(scope="module")
def single(base, tmp_path_factory):
    """One process, batch 2: the global batch of two ranks x batch 1."""
    root = _workdir(base, tmp_path_factory.mktemp("single"), sft_batch=2)
    out = _launch(root, _env(root, 1), "stages.sft")
    assert out.returncode == 0, out.stderr[-3000:]
    return root


@pytest.mark.parametrize(
    ("config", "port"),
    [
        pytest.param("", 29651, marks=SLOW, id="ddp"),
        pytest.param("infra/accelerate/zero2.yaml", 29652, marks=SLOW, id="zero2"),
        pytest.param("infra/accelerate/zero3.yaml", 29653, id="zero3"),  # CI's default tier runs this one
    ],
)
def test_two_nodes_train_sft_and_grpo_like_one_process(config, port, base, single, tmp_path):
    import torch

    root = _workdir(base, tmp_path, sft_batch=1)
    env = _env(root, 2, config, port)
    shown = _launch(root, {**env, "P3_NODES_HERE": "0"}, "--print", "stages.sft")
    assert "--num_machines 2 --machine_rank 0" in shown.stdout and (config or "--multi_gpu") in shown.stdout

    out = _launch(root, env, "stages.sft")
    assert out.returncode == 0, out.stderr[-4000:]
    _published_once(root, root / "models/sft", "sft")
    one, two = _weights(single / "models/sft"), _weights(root / "models/sft")
    lr_step = 2 * yaml.safe_load((root / "params.yaml").read_text())["sft"]["trainer"]["learning_rate"]
    diffs = torch.cat([(one[k].float() - two[k].float()).abs().flatten() for k in one])
    assert diffs.max() <= lr_step  # at most one Adam step apart
    assert (diffs > 1e-5).float().mean() < 0.01  # ... on under 1 % of the weights
    m1 = json.loads((single / "reports/sft/metrics.json").read_text())
    m2 = json.loads((root / "reports/sft/metrics.json").read_text())
    assert m2["train_loss"] == pytest.approx(m1["train_loss"], abs=1e-3) and m2["steps"] == m1["steps"] == 2

    out = _launch(root, env, "stages.grpo")
    assert out.returncode == 0, out.stderr[-4000:]
    _published_once(root, root / "models/grpo/p3", "grpo-p3")
    metrics = json.loads((root / "reports/grpo/p3/metrics.json").read_text())
    assert metrics["steps"] == 2.0
    assert json.loads((root / "models/grpo-checkpoints/p3/held_out_before.json").read_text())


@SLOW
def test_a_killed_rank_fails_the_launch_and_the_rerun_resumes(base, tmp_path):
    root = _workdir(base, tmp_path, sft_batch=1, sft_steps=6)
    env = _env(root, 2, "", 29654)
    proc = subprocess.Popen(
        [sys.executable, "-m", "autodrive_p3.launch", "stages.sft"], cwd=root, env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    ckpt = root / "models/sft-checkpoints"
    deadline = time.time() + 400
    while not (ckpt / "checkpoint-2" / "trainer_state.json").is_file():
        assert proc.poll() is None and time.time() < deadline, "no checkpoint-2 before the kill"
        time.sleep(0.2)
    trainers = [int(p.name) for p in Path("/proc").iterdir() if p.name.isdigit() and _in_tree(int(p.name), proc.pid)]
    rank1 = [p for p in trainers if _env_of(p).get("RANK") == "1"]  # the training process, not its launcher
    assert rank1, "rank 1's training process was not found"
    os.kill(rank1[0], signal.SIGKILL)  # a node lost mid-run
    assert proc.wait(timeout=300) != 0  # the launch fails: a rerun (Prefect's retry) follows
    out = _launch(root, {**env, "P3_MAIN_PROCESS_PORT": "29655"}, "stages.sft")
    assert out.returncode == 0, out.stderr[-4000:]
    metrics = json.loads((root / "reports/sft/metrics.json").read_text())
    assert metrics["resumed_from_step"] >= 2 and metrics["steps"] == 6


def _in_tree(pid: int, ancestor: int) -> bool:
    while pid > 1:
        if pid == ancestor:
            return True
        try:
            pid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
        except (FileNotFoundError, IndexError, ValueError):
            return False
    return False


def _env_of(pid: int) -> dict[str, str]:
    try:
        raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    except (FileNotFoundError, PermissionError):
        return {}
    return dict(item.decode(errors="replace").split("=", 1) for item in raw if b"=" in item)
