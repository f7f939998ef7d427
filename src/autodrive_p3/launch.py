"""Start a training stage the way params.yaml's ``launch:`` section says: one plain process, or ``accelerate launch``.

The dvc.yaml commands of the training stages are ``python -m autodrive_p3.launch stages.<name> [args]``. On the
embedded default (one process, no accelerate config) this replaces itself with ``python -m stages.<name>`` (an
``exec``: no second process, no accelerate import). Otherwise it replaces itself with::

    accelerate launch [--config_file <launch.config> | --multi_gpu] --num_machines N --machine_rank R \\
        --main_process_ip IP --main_process_port PORT --num_processes P -m stages.<name> [args]

so ``dvc repro`` itself runs the distributed launch. Every key can be set per node in the environment
(``P3_NUM_MACHINES``, ``P3_MACHINE_RANK``, ``P3_MAIN_PROCESS_IP``, ``P3_MAIN_PROCESS_PORT``, ``P3_NUM_PROCESSES``,
``P3_CONFIG``): the Slurm and Kubernetes job templates in infra/ set them from the scheduler's node index.

Scheduler fan-out: in a Slurm job (``P3_FANOUT=srun``, infra/slurm) the first node runs ``srun`` with one task per
node, each task this module with ``P3_MACHINE_RANK=$SLURM_NODEID``; in the Kubernetes Indexed Job
(infra/prefect/gpu-kubernetes.json) pod 0 runs the flow and writes each stage it starts to ``P3_FOLLOW_DIR`` on the
shared volume, and pods 1..N-1 run ``--follow``, joining each announced stage with their index as machine rank.

``--print`` prints the command instead of running it. ``--nodes-here`` starts every machine rank on this host
(``P3_NODES_HERE=1`` does the same): the two-"node" test on 127.0.0.1, one launcher per rank; the first one to
fail stops the others, and its exit status is returned.

Run:  python -m autodrive_p3.launch stages.sft
      P3_NUM_PROCESSES=8 P3_CONFIG=infra/accelerate/zero2.yaml python -m autodrive_p3.launch --print stages.sft
"""

from __future__ import annotations

import dataclasses
import json
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from autodrive_p3.config import ConfigError, LaunchConfig, load_params


def resolve(section: LaunchConfig, env: Mapping[str, str] = os.environ) -> LaunchConfig:
    """``section`` with each ``P3_<KEY>`` of ``env`` applied; a bad value raises naming the variable."""
    changes = {}
    for field in dataclasses.fields(LaunchConfig):
        name = f"P3_{field.name.upper()}"
        if name in env:
            raw = env[name]
            if field.type in (int, "int"):
                try:
                    changes[field.name] = int(raw)
                except ValueError:
                    raise ConfigError(f"environment {name}: expected an integer, got {raw!r}") from None
            else:
                changes[field.name] = raw
    machines = changes.get("num_machines", section.num_machines)
    if "P3_NUM_PROCESSES" not in env and env.get("P3_GPUS_PER_NODE"):  # a job template: GPUs per node x nodes
        changes["num_processes"] = machines * int(env["P3_GPUS_PER_NODE"])
    try:
        return dataclasses.replace(section, **changes)
    except ValueError as e:
        raise ConfigError(f"launch (params.yaml + P3_* environment): {e}") from None


def single_process(cfg: LaunchConfig) -> bool:
    return cfg.num_processes == 1 and cfg.num_machines == 1 and not cfg.config


def command(cfg: LaunchConfig, module: str, args: Sequence[str] = (), python: str = sys.executable) -> list[str]:
    """The argv that runs ``module`` under ``cfg``.

    Example:
        >>> command(LaunchConfig(), "stages.sft", python="python")
        ['python', '-m', 'stages.sft']
        >>> cfg = LaunchConfig(num_machines=2, machine_rank=1, num_processes=16, config="infra/accelerate/zero3.yaml")
        >>> " ".join(command(cfg, "stages.grpo", ["p3"], python="python"))  # doctest: +NORMALIZE_WHITESPACE
        'python -m accelerate.commands.launch --config_file infra/accelerate/zero3.yaml --num_machines 2
         --machine_rank 1 --main_process_ip 127.0.0.1 --main_process_port 29500 --num_processes 16
         --dynamo_backend no -m stages.grpo p3'
    """
    if single_process(cfg):
        return [python, "-m", module, *args]
    how = ["--config_file", cfg.config] if cfg.config else ["--multi_gpu"]  # DDP (gloo where there is no CUDA)
    return [
        python,
        "-m",
        "accelerate.commands.launch",
        *how,
        *("--num_machines", str(cfg.num_machines), "--machine_rank", str(cfg.machine_rank)),
        *("--main_process_ip", cfg.main_process_ip, "--main_process_port", str(cfg.main_process_port)),
        *("--num_processes", str(cfg.num_processes), "--dynamo_backend", "no"),
        "-m",
        module,
        *args,
    ]


def srun_command(cfg: LaunchConfig, module: str, args: Sequence[str]) -> list[str]:
    """Inside a Slurm job (``P3_FANOUT=srun``): one task per node, each node's launcher with its node index.

    Example:
        >>> cfg = LaunchConfig(num_machines=2, num_processes=16, main_process_ip="gpu01")
        >>> " ".join(srun_command(cfg, "stages.sft", []))  # doctest: +ELLIPSIS
        'srun --nodes 2 --ntasks 2 --ntasks-per-node 1 --kill-on-bad-exit=1 env P3_FANOUT= ... stages.sft'
    """
    inner = shlex.join([sys.executable, "-m", "autodrive_p3.launch", module, *args])
    n = str(cfg.num_machines)
    return [
        *("srun", "--nodes", n, "--ntasks", n, "--ntasks-per-node", "1", "--kill-on-bad-exit=1"),
        *("env", "P3_FANOUT=", f"P3_MAIN_PROCESS_IP={cfg.main_process_ip}", "bash", "-c"),
        f'P3_MACHINE_RANK="$SLURM_NODEID" exec {inner}',
    ]


def announce(folder: Path, module: str, args: Sequence[str]) -> None:
    """Rank 0 under Kubernetes: tell the other pods (``--follow``) which stage to join, through the shared volume."""
    folder.mkdir(parents=True, exist_ok=True)
    spec = folder / "spec.json"
    seq = json.loads(spec.read_text())["seq"] + 1 if spec.is_file() else 1
    tmp = folder / ".spec.json.tmp"
    tmp.write_text(json.dumps({"seq": seq, "module": module, "args": list(args)}))
    tmp.rename(spec)  # whole or not at all


def follow(cfg: LaunchConfig, folder: Path, poll_s: float = 1.0) -> int:
    """Pods 1..N-1 of the Kubernetes Indexed Job: join each stage rank 0 announces; the Job ends with pod 0."""
    done = 0
    while True:
        spec = folder / "spec.json"
        if spec.is_file() and (s := json.loads(spec.read_text()))["seq"] > done:
            done = s["seq"]
            code = subprocess.call(command(cfg, s["module"], s["args"]))
            print(f"autodrive_p3.launch: {s['module']} on machine {cfg.machine_rank} exited {code}", flush=True)
        time.sleep(poll_s)


def run_nodes_here(cfg: LaunchConfig, module: str, args: Sequence[str]) -> int:
    """Every machine rank of ``cfg`` as its own launcher on this host; the first failure stops the rest."""
    procs = [
        subprocess.Popen(command(dataclasses.replace(cfg, machine_rank=r), module, args))
        for r in range(cfg.num_machines)
    ]
    try:
        while True:
            codes = [p.poll() for p in procs]
            failed = [c for c in codes if c not in (None, 0)]
            if failed:
                print(f"autodrive_p3.launch: a node exited {failed[0]}; stopping the others", file=sys.stderr)
                return failed[0]
            if all(c == 0 for c in codes):
                return 0
            time.sleep(0.5)
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


def close_process_group() -> None:
    """End the process group a multi-process launch opened (accelerate, DeepSpeed), if any, before the stage's
    interpreter exits. Left to the interpreter's teardown, a rank can abort after its work is done ("terminate called
    without an active exception", SIGABRT: seen once in three two-rank ZeRO-3 runs) and fail the launch. A plain
    single process has no group: then this does nothing."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    show = "--print" in argv
    here = "--nodes-here" in argv or os.environ.get("P3_NODES_HERE") == "1"
    argv = [a for a in argv if a not in ("--print", "--nodes-here")]
    cfg = resolve(load_params().launch)
    if argv == ["--follow"]:
        return follow(cfg, Path(os.environ["P3_FOLLOW_DIR"]))
    if not argv:
        raise SystemExit(
            "usage: python -m autodrive_p3.launch [--print] [--nodes-here] stages.<name> [args] | --follow"
        )
    module, args = argv[0], argv[1:]
    if here and cfg.num_machines > 1 and not show:
        return run_nodes_here(cfg, module, args)
    if os.environ.get("P3_FANOUT") == "srun" and cfg.num_machines > 1:
        cmd = srun_command(cfg, module, args)
    else:
        cmd = command(cfg, module, args)
    if show:
        print(shlex.join(cmd))
        return 0
    if os.environ.get("P3_FOLLOW_DIR") and cfg.num_machines > 1 and cfg.machine_rank == 0 and cmd[0] != "srun":
        announce(Path(os.environ["P3_FOLLOW_DIR"]), module, args)
    sys.stdout.flush()
    os.execvp(cmd[0], cmd)  # this process becomes the stage (or the accelerate launcher)
    return 0  # not reached


if __name__ == "__main__":
    raise SystemExit(main())
