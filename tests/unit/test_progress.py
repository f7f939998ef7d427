"""Progress bars on the long steps (world scenes, build_data key frames / logs, evaluate answers): shown on a
terminal, quiet under CI and when stderr is not a terminal."""

from __future__ import annotations

import io
import sys

import pytest

from autodrive_p3.progress import counter, quiet


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def on_terminal(monkeypatch) -> Terminal:
    """stderr a terminal, CI unset (in the test body: pytest's capture swaps sys.stderr after fixtures ran)."""
    monkeypatch.delenv("CI", raising=False)
    out = Terminal()
    monkeypatch.setattr(sys, "stderr", out)
    return out


def test_quiet_under_ci_or_without_a_terminal(monkeypatch):
    on_terminal(monkeypatch)
    assert not quiet()
    for value in ("true", "1", "yes"):
        monkeypatch.setenv("CI", value)
        assert quiet()
    monkeypatch.setenv("CI", "false")
    assert not quiet()
    monkeypatch.setattr(sys, "stderr", io.StringIO())  # a log file, a captured stage
    assert quiet()


def _square(x: int) -> int:
    return x * x


@pytest.mark.parametrize("workers", [1, 2])
def test_world_scenes_count_on_the_bar(monkeypatch, workers):
    from autodrive_p3.world.build import _map

    terminal = on_terminal(monkeypatch)
    assert _map(_square, [(1,), (2,), (3,)], workers, "world nuscenes") == [1, 4, 9]  # in order either way
    assert "world nuscenes" in terminal.getvalue() and "3/3" in terminal.getvalue()


def test_build_frames_count_on_the_bar(monkeypatch):
    terminal = on_terminal(monkeypatch)
    bar, update = counter("build_data nuscenes", "key frame")
    with bar:
        update(4, 10)
        update(6, 10)
    assert "build_data nuscenes" in terminal.getvalue() and "10/10" in terminal.getvalue()


def test_evaluate_answers_count_on_the_bar(tmp_path, monkeypatch):
    from autodrive_p3.evaluation.baselines import BaselinePolicy
    from autodrive_p3.evaluation.run import answer
    from tests.factories import make_samples

    samples = make_samples(tmp_path, "nuscenes", 3, "test")
    terminal = on_terminal(monkeypatch)
    generations = answer(BaselinePolicy("gt"), samples, "fast", True, "gt nuscenes")
    assert [g.sample_id for g in generations] == [s.sample_id for s in samples]
    assert "gt nuscenes" in terminal.getvalue() and "3/3" in terminal.getvalue()
    monkeypatch.setenv("CI", "true")
    quiet_out = Terminal()
    monkeypatch.setattr(sys, "stderr", quiet_out)
    answer(BaselinePolicy("gt"), samples, "fast", True, "gt nuscenes")
    assert quiet_out.getvalue() == ""
