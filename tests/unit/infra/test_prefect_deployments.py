"""prefect.yaml, the work pools' base job templates and the launcher's commands, checked without any cluster.

prefect.yaml is read by Prefect's own deployment model; every base job template is rendered with Prefect's own
templating (the values a worker fills in), then checked for what a multi-node run needs: a Kubernetes Indexed Job
of N pods with 8 GPUs each that find pod 0 through the headless Service, and a Slurm job whose first node runs the
flow while ``srun`` starts one launcher per node with its node index.
"""

from __future__ import annotations

import importlib
import json
import os
import shlex
import subprocess
import sys

import jsonschema
import pytest
import yaml
from prefect.cli.deploy._models import PrefectYamlModel
from prefect.utilities.templating import apply_values, find_placeholders

from tests.factories import REPO_ROOT

TEMPLATES = {p.stem: p for p in (REPO_ROOT / "infra" / "prefect").glob("*.json")}


def _deployments() -> dict:
    model = PrefectYamlModel.model_validate(yaml.safe_load((REPO_ROOT / "prefect.yaml").read_text()))
    return {d.name: d for d in model.deployments}


def test_prefect_yaml_deploys_the_flows_onto_the_two_pools():
    deps = _deployments()
    assert set(deps) == {"pipeline", "stage", "stage-local", "sweep", "reproduce"}
    assert {d.work_pool.name for d in deps.values()} == {"local", "gpu"}
    for d in deps.values():
        path, name = d.entrypoint.split(":")
        module = importlib.import_module(path.removesuffix(".py").replace("/", "."))
        assert callable(getattr(module, name)), d.entrypoint
    (schedule,) = deps["pipeline"].schedules
    assert schedule.cron == "0 2 * * *" and schedule.active is False  # created paused
    assert deps["stage"].work_pool.name == "gpu" and deps["stage"].parameters["stage"] == "sft"


def _render(name: str, **values) -> dict:
    template = json.loads(TEMPLATES[name].read_text())
    props = template["variables"]["properties"]
    jsonschema.Draft202012Validator.check_schema(template["variables"])
    used = {p.name for p in find_placeholders(template["job_configuration"])}
    assert used <= set(props), f"{name}: placeholders without a variable: {used - set(props)}"
    filled = {k: v.get("default", {} if v.get("type") == "object" else None) for k, v in props.items()} | values
    jsonschema.validate(filled | {"name": "flow-run"}, template["variables"])
    return apply_values(template["job_configuration"], filled | {"name": "flow-run"})


def test_local_pool_is_prefects_process_template():
    job = _render("local", working_dir="/tmp")
    assert job["working_dir"] == "/tmp" and job["command"] is None  # the worker's `prefect flow-run execute`


def test_kubernetes_template_is_an_indexed_job_of_8_gpu_pods_joined_by_a_headless_service():
    job = _render("gpu-kubernetes", nodes=4, accelerate_config="infra/accelerate/zero3.yaml")
    manifest = job["job_manifest"]
    spec = manifest["spec"]
    assert manifest["kind"] == "Job" and spec["completionMode"] == "Indexed"
    assert spec["completions"] == spec["parallelism"] == 4
    assert spec["successPolicy"] == {"rules": [{"succeededIndexes": "0"}]}  # pod 0 runs the flow
    pod = spec["template"]["spec"]
    (container,) = pod["containers"]
    assert container["resources"]["limits"]["nvidia.com/gpu"] == 8
    env = {e["name"]: e.get("value") for e in container["env"]}
    assert all(isinstance(v, str) for v in env.values() if v is not None)  # Kubernetes takes string values only
    script = container["args"][0]
    assert "P3_NUM_MACHINES=4 P3_GPUS_PER_NODE=8 P3_MAIN_PROCESS_PORT=29500" in script
    assert env["P3_CONFIG"] == "infra/accelerate/zero3.yaml"
    service = yaml.safe_load((REPO_ROOT / "infra" / "kubernetes" / "rendezvous-service.yaml").read_text())
    assert service["kind"] == "Service" and service["spec"]["clusterIP"] == "None"  # headless: one DNS name per pod
    assert pod["subdomain"] == service["metadata"]["name"]
    assert env["P3_MAIN_PROCESS_IP"] == f"$(JOB_NAME)-0.{service['metadata']['name']}"  # pod 0's hostname
    labels = spec["template"]["metadata"]["labels"]
    assert service["spec"]["selector"].items() <= labels.items()
    assert "prefect flow-run execute" in script and "autodrive_p3.launch --follow" in script
    assert 'P3_MACHINE_RANK="$JOB_COMPLETION_INDEX"' in script


def test_slurm_template_submits_sbatch_and_fans_out_with_srun(tmp_path):
    job = _render("gpu-slurm", nodes=3)
    cmd = shlex.split(job["command"])
    assert cmd[0] == "infra/slurm/submit.sh"
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "sbatch").write_text('#!/bin/sh\necho "$@" > "$SBATCH_LOG"\nenv | grep ^P3_ >> "$SBATCH_LOG" || true\n')
    (fake / "sbatch").chmod(0o755)
    log = tmp_path / "sbatch.log"
    env = {**os.environ, "PATH": f"{fake}:{os.environ['PATH']}", "SBATCH_LOG": str(log)}
    subprocess.run([REPO_ROOT / cmd[0], *cmd[1:]], cwd=tmp_path, env=env, check=True)
    args = log.read_text().split()
    assert args[args.index("--nodes") + 1] == "3" and args[args.index("--gpus-per-node") + 1] == "8"
    assert "--wait" in args and args[-1] == "infra/slurm/flow-run.sbatch"  # the flow run lasts as long as the job
    exports = next(a for a in args if a.startswith("ALL,"))
    assert "P3_NUM_MACHINES=3" in exports and "P3_FANOUT=srun" in exports
    assert subprocess.run(["bash", "-n", REPO_ROOT / "infra/slurm/flow-run.sbatch"]).returncode == 0


def _launch(*args, **env) -> str:
    return subprocess.run(
        [sys.executable, "-m", "autodrive_p3.launch", "--print", *args],
        cwd=REPO_ROOT, env={**os.environ, **env}, capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip


def test_the_embedded_default_is_one_plain_process():
    assert shlex.split(_launch("stages.sft"))[1:] == ["-m", "stages.sft"]  # no accelerate, no second process


def test_paper_scale_goes_through_accelerate_with_deepspeed():
    cmd = _launch("stages.grpo", "p3", P3_NUM_MACHINES="2", P3_MACHINE_RANK="1", P3_GPUS_PER_NODE="8",
                  P3_MAIN_PROCESS_IP="gpu01", P3_CONFIG="infra/accelerate/zero3.yaml")  # fmt: skip
    assert "-m accelerate.commands.launch --config_file infra/accelerate/zero3.yaml" in cmd
    assert "--num_machines 2 --machine_rank 1 --main_process_ip gpu01" in cmd and "--num_processes 16" in cmd
    assert cmd.endswith("-m stages.grpo p3")


def test_srun_gives_every_node_its_own_machine_rank():
    env = {"P3_NUM_MACHINES": "2", "P3_GPUS_PER_NODE": "8", "P3_MAIN_PROCESS_IP": "gpu01", "P3_FANOUT": "srun"}
    srun = shlex.split(_launch("stages.sft", **env))
    assert srun[:8] == ["srun", "--nodes", "2", "--ntasks", "2", "--ntasks-per-node", "1", "--kill-on-bad-exit=1"]
    # what srun runs on node 1 (its env, then bash -c), asked to print instead of exec
    node = subprocess.run(
        [*srun[8:-1], srun[-1] + " --print"], cwd=REPO_ROOT, env={**os.environ, **env, "SLURM_NODEID": "1"},
        capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    assert "--num_machines 2 --machine_rank 1 --main_process_ip gpu01" in node and "--num_processes 16" in node


@pytest.mark.parametrize(("var", "value", "message"), [
    ("P3_MACHINE_RANK", "x", "environment P3_MACHINE_RANK: expected an integer"),
    ("P3_MACHINE_RANK", "2", "machine_rank 2 is outside 0..0"),
])  # fmt: skip
def test_a_bad_launch_setting_is_named(var, value, message):
    out = subprocess.run(
        [sys.executable, "-m", "autodrive_p3.launch", "--print", "stages.sft"],
        cwd=REPO_ROOT, env={**os.environ, var: value}, capture_output=True, text=True,
    )  # fmt: skip
    assert out.returncode != 0 and message in out.stderr
