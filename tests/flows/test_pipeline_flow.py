"""The Prefect flow runs real DVC stages, under Prefect's test harness (a real temporary Prefect server)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest
from prefect.testing.utilities import prefect_test_harness

from flows.pipeline import dvc_stages, pipeline


@pytest.fixture(scope="module")
def harness():
    with prefect_test_harness(server_startup_timeout=120):
        yield


@pytest.fixture
def dvc_repo(tmp_path):
    def run(*cmd):
        subprocess.run(cmd, cwd=tmp_path, check=True, capture_output=True)

    run("git", "init", "-q")
    run(sys.executable, "-m", "dvc", "init", "-q")
    (tmp_path / "params.yaml").write_text("a:\n  n: 3\n")
    (tmp_path / "dvc.yaml").write_text(
        textwrap.dedent(
            f"""\
            stages:
              first:
                cmd: {sys.executable} -c "open('one.txt','w').write('1')"
                params: [a.n]
                outs: [one.txt]
              second:
                cmd: {sys.executable} -c "open('two.txt','w').write(open('one.txt').read()+'2')"
                deps: [one.txt]
                outs: [two.txt]
            """
        )
    )
    return tmp_path


def test_flow_runs_dvc_stages_in_order(harness, dvc_repo):
    assert dvc_stages(dvc_repo) == ["first", "second"]
    assert pipeline(root=str(dvc_repo)) == ["first", "second"]
    assert (dvc_repo / "two.txt").read_text() == "12"
    assert (dvc_repo / "dvc.lock").exists()


def test_failing_stage_fails_the_flow(harness, dvc_repo):
    (dvc_repo / "dvc.yaml").write_text(f'stages:\n  bad:\n    cmd: {sys.executable} -c "raise SystemExit(3)"\n')
    with pytest.raises(RuntimeError, match="dvc repro bad failed"):
        pipeline(stages=["bad"], root=str(dvc_repo), retries=0)


def test_flaky_stage_is_retried(harness, dvc_repo):
    # fails on its first attempt (leaving a marker), succeeds on the retry
    script = "import os,sys; os.path.exists('tried') or (open('tried','w').close(), sys.exit(1)); open('ok.txt','w')"
    (dvc_repo / "dvc.yaml").write_text(
        f'stages:\n  flaky:\n    cmd: {sys.executable} -c "{script}"\n    outs: [ok.txt]\n'
    )
    assert pipeline(stages=["flaky"], root=str(dvc_repo), retries=1, retry_delay_s=0) == ["flaky"]
    assert (dvc_repo / "ok.txt").exists() and (dvc_repo / "tried").exists()


def test_stage_flow_passes_the_node_layout_to_the_launch(harness, dvc_repo, monkeypatch):
    from flows.pipeline import stage

    monkeypatch.delenv("P3_MAIN_PROCESS_IP", raising=False)
    (dvc_repo / "dump.py").write_text(
        "import os, json\n"
        "json.dump({k: v for k, v in os.environ.items() if k.startswith('P3_')}, open('env.json', 'w'))\n"
    )
    (dvc_repo / "dvc.yaml").write_text(f"stages:\n  train:\n    cmd: {sys.executable} dump.py\n")
    assert stage("train", nodes=2, processes_per_node=3, root=str(dvc_repo), retries=0) == ["train"]
    env = __import__("json").loads((dvc_repo / "env.json").read_text())
    # two nodes, no scheduler placing them: both on this host (127.0.0.1), 2 x 3 processes in all
    assert env == {"P3_NUM_MACHINES": "2", "P3_NUM_PROCESSES": "6", "P3_NODES_HERE": "1"}


def test_stage_output_is_in_the_task_log(harness, dvc_repo, caplog):
    # stderr too (the trainer's progress and warnings), line by line as the stage writes it
    (dvc_repo / "talk.py").write_text("import sys\nprint('to stdout')\nprint('to stderr', file=sys.stderr)\n")
    (dvc_repo / "dvc.yaml").write_text(f"stages:\n  talk:\n    cmd: {sys.executable} talk.py\n")
    with caplog.at_level("INFO"):
        pipeline(stages=["talk"], root=str(dvc_repo), retries=0)
    messages = [r.getMessage() for r in caplog.records]
    assert "to stdout" in messages and "to stderr" in messages
