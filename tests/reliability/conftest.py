"""Counts of the reliability suite (P3-13): inputs tried / handled per target, printed after the run."""

from __future__ import annotations

from collections import Counter

import pytest

TRIED: Counter = Counter()
HANDLED: Counter = Counter()


@pytest.fixture(scope="session")
def tally():
    """``tally(target, ok)`` records one input tried on ``target`` and whether it was handled."""

    def record(target: str, ok: bool) -> None:
        TRIED[target] += 1
        HANDLED[target] += bool(ok)

    return record


def pytest_terminal_summary(terminalreporter):
    if TRIED:
        terminalreporter.section("reliability: inputs tried / handled")
        for target in sorted(TRIED):
            terminalreporter.write_line(f"{target}: {TRIED[target]} tried, {HANDLED[target]} handled")
        terminalreporter.write_line(f"total: {sum(TRIED.values())} tried, {sum(HANDLED.values())} handled")
