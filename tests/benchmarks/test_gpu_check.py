"""benchmarks/gpu_check.sh: the prepared GPU check runs its whole code path on CPU at toy sizes (--cpu-smoke)."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys

from tests.conftest import REPO_ROOT

SCRIPT = REPO_ROOT / "benchmarks" / "gpu_check.py"


def test_gpu_check_imports_only_the_standard_library_at_module_level():
    # The GPU machine may lack everything but torch and transformers: a missing package must reach preflight().
    tree = ast.parse(SCRIPT.read_text())
    top = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            top |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            top.add(node.module.split(".")[0])
    assert top <= set(sys.stdlib_module_names) | {"__future__"}, top - set(sys.stdlib_module_names)


def test_gpu_check_cpu_smoke_prints_every_row(tmp_path):
    out = tmp_path / "rows.json"
    env = {**os.environ, "PYTHON": sys.executable, "CUDA_VISIBLE_DEVICES": "", "OMP_NUM_THREADS": "1"}
    env.pop("PYTHONPATH", None)
    args = ["--cpu-smoke", "--repeats", "1", "--train-steps", "1", "--json", str(out)]
    run = subprocess.run(
        ["bash", str(REPO_ROOT / "benchmarks" / "gpu_check.sh"), *args],
        cwd=tmp_path,  # the script finds the repo itself
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "P3-10 GPU check on CPU" in run.stdout and "fast / detailed Hz" in run.stdout
    rows = json.loads(out.read_text())["rows"]
    gen = {(r["mode"], r["batch"]): r for r in rows if r["part"] == "generate"}
    assert set(gen) == {(m, b) for m in ("fast", "detailed") for b in (1, 8)}
    for (mode, batch), r in gen.items():  # every row generated exactly its mode's budget
        assert r["status"] == "ok" and r["new_tokens"] == batch * {"fast": 6, "detailed": 18}[mode], r
        assert r["hz"] > 0 and r["tokens_per_s"] > 0
    trained = {r["part"]: r for r in rows if r["part"] in ("sft-tiny", "grpo-tiny")}
    # TRL is installed here, so both training rows ran
    assert {p: r["status"] for p, r in trained.items()} == {"sft-tiny": "ok", "grpo-tiny": "ok"}


def test_gpu_check_refuses_to_run_without_cuda_unless_smoke(tmp_path):
    env = {**os.environ, "CUDA_VISIBLE_DEVICES": ""}
    run = subprocess.run([sys.executable, str(SCRIPT)], env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and "no CUDA device" in run.stderr


def test_gpu_check_runs_with_torch_and_transformers_only(tmp_path):
    # The GPU machine may have neither TRL nor the pipeline's own stack: with them hidden (None in sys.modules makes
    # both `import` and importlib.util.find_spec see them absent) generation runs and training says skipped.
    hidden = ["trl", "datasets", "accelerate", "scipy", "pyarrow", "pandas", "mlflow", "prefect", "dvc", "deepspeed"]
    code = (
        f"import runpy, sys\nfor m in {hidden!r}:\n    sys.modules[m] = None\n"
        f"sys.argv = ['gpu_check.py', '--cpu-smoke', '--repeats', '1', '--json', {str(tmp_path / 'rows.json')!r}]\n"
        f"runpy.run_path({str(SCRIPT)!r}, run_name='__main__')\n"
    )
    env = {**os.environ, "CUDA_VISIBLE_DEVICES": "", "OMP_NUM_THREADS": "1"}
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    rows = json.loads((tmp_path / "rows.json").read_text())["rows"]
    assert [r["status"] for r in rows if r["part"] == "generate"] == ["ok"] * 4
    assert {r["part"]: r["status"] for r in rows if r["part"].endswith("-tiny")} == {
        "sft-tiny": "skipped",
        "grpo-tiny": "skipped",
    }
