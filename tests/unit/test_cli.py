"""The CLI from any directory: packaged defaults or --params; user errors are one line, exit status 1."""

from __future__ import annotations

import pytest

from autodrive_p3.cli import main
from autodrive_p3.config import PACKAGED_PARAMS, find_params
from tests.factories import REPO_ROOT

PROFILE = sorted((REPO_ROOT / "infra" / "profiles").glob("*.yaml"))[0]


def test_runs_outside_a_checkout_with_the_packaged_defaults(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # no params.yaml here or above (tmp is outside the repository)
    assert find_params() == PACKAGED_PARAMS
    assert main(["profile", str(PROFILE)]) == 0  # needed ./params.yaml (a full traceback) before
    assert capsys.readouterr().out.startswith("-S ")


def test_params_yaml_is_found_from_a_sub_folder(tmp_path, monkeypatch):
    (tmp_path / "params.yaml").write_text("x: 1\n")
    (tmp_path / "a" / "b").mkdir(parents=True)
    monkeypatch.chdir(tmp_path / "a" / "b")
    assert find_params() == tmp_path / "params.yaml"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["show", "s07", "--params", "missing.yaml"], "error: missing.yaml: file not found"),
        (
            ["build", "navsim", "--root", "nowhere", "--split", "x", "--out", "o.parquet"],
            "error: nowhere/navsim_logs/x",
        ),
    ],
)
def test_user_errors_are_one_line(tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 1
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error")]
    assert len(err) == 1 and err[0].startswith(message)
    assert "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["no-such-command"], "No such command"), (["profile", "--no-such-option"], "No such option")],
)
def test_usage_errors_print_usage_not_a_traceback(capsys, argv, message):
    # typer's own copy of click raised past the handler of the click package's exceptions (a traceback)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Usage:" in err and "Traceback" not in err


def test_help_prints_brackets_as_written(capsys):
    """Rich read ``[[x, y, h] x 8]`` as a style tag and printed ``[ x 8]``; every help text is escaped."""
    assert main(["score", "navsim", "--help"]) == 0
    out = " ".join(capsys.readouterr().out.replace("│", " ").split())
    assert '"poses": [[x, y, h] x 8]' in out
