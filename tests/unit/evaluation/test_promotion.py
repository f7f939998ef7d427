"""The promotion gates: a paired-bootstrap win on the primary metric, margins on the others, unparsable cap."""

from __future__ import annotations

import pytest

from autodrive_p3.evaluation.promotion import check_policy, decide, gate


def rows(**metrics: list[float]) -> dict[str, dict]:
    n = len(next(iter(metrics.values())))
    return {f"s{i}": {m: float(v[i]) for m, v in metrics.items()} for i in range(n)}


@pytest.mark.parametrize(
    ("cand", "ref", "passed"),
    [
        ([1.0, 1.1, 0.9, 1.0], [2.0, 2.1, 1.9, 2.0], True),  # lower L2 on every sample: the CI is above 0
        ([2.0, 2.1, 1.9, 2.0], [1.0, 1.1, 0.9, 1.0], False),  # higher L2: a loss
        ([1.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0], False),  # a tie: the lower bound is 0, not above it
        ([0.0, 3.0, 0.0, 3.0], [3.0, 0.0, 3.0, 0.1], False),  # a small mean win with a CI across 0
    ],
)
def test_primary_must_win_with_the_ci_above_zero(cand, ref, passed):
    assert (
        gate(rows(**{"stp3/l2_avg": cand}), rows(**{"stp3/l2_avg": ref}), "stp3/l2_avg", {}, 500)["passed"] is passed
    )


def test_higher_is_better_metrics_are_signed():
    g = gate(rows(pdms_v1=[0.9, 0.8, 0.9]), rows(pdms_v1=[0.5, 0.4, 0.5]), "pdms_v1", {}, 500)
    assert g["passed"] and g["checks"][0]["delta"] == pytest.approx(0.4)


def test_margin_metrics_may_not_get_worse_beyond_the_margin():
    cand = rows(**{"stp3/l2_avg": [1.0, 1.0, 1.0], "stp3/collision_avg": [0.0, 0.3, 0.0]})
    ref = rows(**{"stp3/l2_avg": [2.0, 2.0, 2.0], "stp3/collision_avg": [0.0, 0.0, 0.0]})
    assert gate(cand, ref, "stp3/l2_avg", {"stp3/collision_avg": 0.2}, 500)["passed"]  # worse by 0.1 <= 0.2
    g = gate(cand, ref, "stp3/l2_avg", {"stp3/collision_avg": 0.05}, 500)
    assert not g["passed"] and [c["passed"] for c in g["checks"]] == [True, False]


def test_unpaired_samples_fail_with_the_reason():
    g = gate({"a": {"pdms_v1": 1.0}}, {"b": {"pdms_v1": 0.0}}, "pdms_v1", {}, 200)
    assert not g["passed"] and "different test samples" in g["reason"]


def test_decide_without_references_applies_the_unparsable_cap():
    cand = rows(unparsable_rate=[0.0, 1.0, 1.0, 0.0], pdms_v1=[1.0, 0.0, 0.0, 1.0])
    assert decide(cand, {}, "pdms_v1", {}, 0.5)["passed"]
    assert not decide(cand, {}, "pdms_v1", {}, 0.4)["passed"]


def test_unknown_metrics_in_the_policy_are_named():
    with pytest.raises(ValueError, match=r"register.margins.l2: unknown metric"):
        check_policy({"nuscenes": "stp3/l2_avg"}, {"l2": 0.1})
    with pytest.raises(ValueError, match=r"register.primary.navsim: unknown metric 'pdms'"):
        check_policy({"navsim": "pdms"}, {})
