"""benchmarks/bench_inference.py: both backends in both modes, the openai one through a real loopback HTTP server."""

from __future__ import annotations

import sys

import pytest

from tests.conftest import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT / "benchmarks"))

import bench_inference  # noqa: E402


def test_p90_is_the_nearest_rank():
    assert bench_inference.p90([float(x) for x in range(1, 11)]) == 9.0
    assert bench_inference.p90([3.0]) == 3.0


@pytest.mark.slow
def test_bench_inference_rows_per_backend_and_mode(capsys):
    result = bench_inference.run(None, None, n=2, batch=2, concurrency=2)
    rows = {(r["backend"], r["mode"]): r for r in result["rows"]}
    assert set(rows) == {(b, m) for b in ("hf", "openai") for m in ("fast", "detailed")}
    for r in rows.values():  # random weights: exactly the mode's budget, through HTTP too
        assert r["samples"] == 2 and r["new_tokens_mean"] == r["budget"] and r["hz"] > 0
        assert r["latency_p90_s"] > 0
    assert rows["hf", "detailed"]["budget"] > rows["hf", "fast"]["budget"]  # the think sections cost tokens
    print(bench_inference.table(result))
    assert "fast / detailed Hz" in capsys.readouterr().out
