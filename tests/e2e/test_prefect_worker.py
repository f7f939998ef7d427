"""Prefect for real: `make prefect-ui` on a free port, `make prefect-deploy`, a worker, `prefect deployment run`.

The deployment ``stage-local`` runs the SFT stage of a small DVC project as two "nodes" on 127.0.0.1 (one CPU
process each, gloo). Rank 1 is killed once checkpoint-2 is written: that attempt of the stage task fails, and
Prefect's task retry reruns ``dvc repro sft``, which resumes from the last checkpoint and completes the flow run.
The stage's output is in the flow run's logs (the UI shows it). Slow tier (``-m distributed``).
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from tests.e2e.test_distributed import _env_of, _in_tree, _workdir, base  # noqa: F401  (base: a fixture)

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
pytestmark = [pytest.mark.slow, pytest.mark.distributed]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str):
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.loads(r.read())


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    port, home = _free_port(), tmp_path_factory.mktemp("prefect-home")
    env = {**os.environ, "PREFECT_HOME": str(home)}
    env.pop("PREFECT_API_URL", None)
    proc = subprocess.Popen(
        ["make", "--no-print-directory", "prefect-ui", f"PREFECT_PORT={port}"], cwd=ROOT, env=env,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    deadline = time.time() + 180
    while True:
        try:
            if _get(f"http://127.0.0.1:{port}/api/health") is True:
                break
        except OSError:
            pass
        assert proc.poll() is None and time.time() < deadline, "the Prefect server did not come up"
        time.sleep(1)
    yield port, {**env, "PREFECT_API_URL": f"http://127.0.0.1:{port}/api"}
    os.killpg(proc.pid, signal.SIGTERM)
    proc.wait(timeout=60)


def test_the_ui_reaches_the_api_on_any_port(server):
    port, _ = server
    assert _get(f"http://127.0.0.1:{port}/ui-settings")["api_url"] == f"http://127.0.0.1:{port}/api"


def _dvc_project(root: Path) -> None:
    (root / "dvc.yaml").write_text(
        "stages:\n  sft:\n    cmd: python -m autodrive_p3.launch stages.sft\n"
        "    deps: [models/base, data/p3/nuscenes/samples.parquet]\n    params: [sft]\n"
        "    outs:\n      - models/sft\n      - models/sft-checkpoints:\n          persist: true\n"
    )
    for cmd in (["git", "init", "-q"], [sys.executable, "-m", "dvc", "init", "-q"]):
        subprocess.run(cmd, cwd=root, check=True, capture_output=True)


@pytest.mark.parametrize("config", ["", "infra/accelerate/zero3.yaml"], ids=["ddp", "zero3"])
def test_a_worker_runs_the_two_node_stage_and_a_killed_rank_is_retried(config, server, base, tmp_path):  # noqa: F811
    port, env = server
    deploy = subprocess.run(
        ["make", "--no-print-directory", "prefect-deploy", f"PREFECT_PORT={port}"], cwd=ROOT, env=env,
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert deploy.returncode == 0, deploy.stdout[-3000:] + deploy.stderr[-3000:]
    pools = subprocess.run([BIN / "prefect", "work-pool", "ls"], env=env, capture_output=True, text=True).stdout
    assert re.search(r"gpu\s+│\s+kubernetes", pools) and re.search(r"local\s+│\s+process", pools)

    root = _workdir(base, tmp_path, sft_batch=1, sft_steps=6)
    _dvc_project(root)
    stage_env = {
        **env,
        "PATH": f"{BIN}:{os.environ['PATH']}",  # dvc's `python` is this venv's
        "PYTHONPATH": str(ROOT),
        "OMP_NUM_THREADS": "1",
        "MLFLOW_TRACKING_URI": f"sqlite:///{root}/mlflow.db",
        "P3_MAIN_PROCESS_PORT": str(_free_port()),
        "P3_CONFIG": config,  # DDP, or DeepSpeed ZeRO-3 (its resume reads the ranks' optimizer shards)
    }
    worker = subprocess.Popen(
        [BIN / "prefect", "worker", "start", "--pool", "local"], env=stage_env, cwd=ROOT,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        out = subprocess.run(
            [BIN / "prefect", "deployment", "run", "autodrive-p3-stage/stage-local",
             "--param", "stage=sft", "--param", "nodes=2", "--param", "processes_per_node=1",
             "--param", f"root={root}", "--param", "retries=1", "--param", "retry_delay_s=1"],
            env=env, capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
        run_id = re.search(r"UUID: ([0-9a-f-]{36})", out).group(1)
        ckpt = root / "models/sft-checkpoints/checkpoint-2/trainer_state.json"
        deadline = time.time() + 420
        while not ckpt.is_file():
            assert worker.poll() is None and time.time() < deadline, "no checkpoint-2 from the worker's run"
            time.sleep(0.2)
        ranks = [
            int(p.name) for p in Path("/proc").iterdir() if p.name.isdigit() and _in_tree(int(p.name), worker.pid)
        ]
        rank1 = [p for p in ranks if _env_of(p).get("RANK") == "1"]
        assert rank1, "rank 1's training process was not found under the worker"
        os.kill(rank1[0], signal.SIGKILL)
        state = _wait_final(env, run_id, deadline=time.time() + 420)
        assert state == "COMPLETED"
    finally:
        os.killpg(worker.pid, signal.SIGTERM)
        worker.wait(timeout=60)
    metrics = json.loads((root / "reports/sft/metrics.json").read_text())
    assert metrics["resumed_from_step"] >= 2 and metrics["steps"] == 6  # the retry resumed
    logs = _logs(env, run_id)
    (tmp_path / "flow-run.log").write_text("\n".join(logs))  # kept for a failure's post-mortem
    assert any("'train_runtime'" in line for line in logs)  # the stage's own output, in the run's log
    assert any("Retrying" in line or "Failed" in line or "failed" in line for line in logs)  # the killed attempt


def _client_call(env: dict, code: str) -> str:
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True, timeout=120
    ).stdout


def _wait_final(env: dict, run_id: str, deadline: float) -> str:
    code = (
        "from prefect.client.orchestration import get_client\n"
        f"with get_client(sync_client=True) as c: print(c.read_flow_run('{run_id}').state.type.value)"
    )
    while True:
        state = _client_call(env, code).strip()
        if state in ("COMPLETED", "FAILED", "CRASHED", "CANCELLED") or time.time() > deadline:
            return state
        time.sleep(3)


def _logs(env: dict, run_id: str) -> list[str]:
    code = (
        "import json\nfrom prefect.client.orchestration import get_client\n"
        "from prefect.client.schemas.filters import LogFilter, LogFilterFlowRunId\n"
        "out = []\n"
        f"with get_client(sync_client=True) as c:\n"
        f"    f = LogFilter(flow_run_id=LogFilterFlowRunId(any_=['{run_id}']))\n"
        "    while page := c.read_logs(f, limit=200, offset=len(out)):\n"
        "        out += [log.message for log in page]\n"
        "print(json.dumps(out))"
    )
    return json.loads(_client_call(env, code))
