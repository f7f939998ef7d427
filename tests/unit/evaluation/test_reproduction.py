"""Statistics and the summary of flows.reproduce: seed intervals, the paired bootstrap, goals, files written."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from autodrive_p3.evaluation.report_reproduction import markdown, mostly_unparsable, readme_block, write_report
from autodrive_p3.evaluation.reproduction import goals, over_seeds, paired_bootstrap, summarize


def test_over_seeds_is_a_student_t_interval():
    r = over_seeds([0.5, 0.7, 0.6])
    # mean 0.6, sd 0.1, t(0.975, 2) = 4.3027: half-width 0.1 * 4.3027 / sqrt(3)
    assert r["mean"] == pytest.approx(0.6)
    assert r["ci95"][1] - r["mean"] == pytest.approx(0.1 * 4.302653 / math.sqrt(3), rel=1e-5)
    assert r["per_seed"] == [0.5, 0.7, 0.6]


def test_over_seeds_keeps_every_seed_even_nan():
    r = over_seeds([0.5, float("nan")])
    assert len(r["per_seed"]) == 2 and math.isnan(r["mean"])


def test_paired_bootstrap_sees_a_shift_that_unpaired_noise_would_hide():
    rng = np.random.default_rng(0)
    base = [rng.normal(0, 5, 200) for _ in range(3)]  # per-sample difficulty, much larger than the effect
    a = [b + 0.3 + rng.normal(0, 0.1, 200) for b in base]
    d = paired_bootstrap(a, base, n_boot=500)
    assert d["mean"] == pytest.approx(0.3, abs=0.02)
    assert 0 < d["ci95"][0] < 0.3 < d["ci95"][1]


def test_paired_bootstrap_interval_covers_zero_without_an_effect():
    rng = np.random.default_rng(1)
    a = [rng.normal(0, 1, 100) for _ in range(3)]
    b = [rng.normal(0, 1, 100) for _ in range(3)]
    lo, hi = paired_bootstrap(a, b, n_boot=500)["ci95"]
    assert lo < 0 < hi


def test_paired_bootstrap_refuses_unpaired_inputs():
    with pytest.raises(ValueError, match="seed 0"):
        paired_bootstrap([[1.0, 2.0]], [[1.0]])


def _run(seed: int, models: dict[str, float]) -> dict:
    """A fake run: nuScenes L2 per model (plus offsets per sample), NAVSIM PDMS, as evaluate would write them."""
    metrics, rows = {}, []
    for model, l2 in models.items():
        per = [l2 + 0.01 * i for i in range(4)]
        pdms = [0.5 - l2 / 10] * 4
        metrics[model] = {
            "nuscenes": {"stp3/l2_avg": float(np.mean(per)), "unparsable_rate": 0.0, "perception": 0.3},
            "navsim": {"pdms_v1": float(np.mean(pdms)), "unparsable_rate": 0.0, "perception": 0.3},
        }
        for i in range(4):
            common = {"model": model, "sample_id": f"s{i}", "unparsable_rate": 0.0, "perception": 0.3}
            rows.append({**common, "benchmark": "nuscenes", "stp3/l2_avg": per[i], "prediction": 0.1})
            rows.append({**common, "benchmark": "navsim", "pdms_v1": pdms[i], "prediction": 0.1})
    return {"metrics": metrics, "rows": rows}


def _runs():
    return {
        s: {
            "p3": _run(s, {"sft": 1.0 + 0.01 * s, "grpo/p3": 0.8, "ego_mlp": 0.9, "constant_velocity": 0.5}),
            "planning_only": _run(s, {"grpo/planning_only": 0.85}),
        }
        for s in (0, 1, 2)
    }


def test_summary_has_every_policy_seed_and_paired_difference():
    s = summarize(_runs(), n_boot=200)
    assert s["seeds"] == [0, 1, 2]
    assert s["policies"]["sft"]["nuscenes"]["stp3/l2_avg"]["per_seed"] == pytest.approx([1.015, 1.025, 1.035])
    assert set(s["policies"]) == {"sft", "grpo/p3", "ego_mlp", "constant_velocity", "grpo/planning_only"}
    d = s["paired"]["p3-sft"]["nuscenes"]["stp3/l2_avg"]
    assert d["mean"] == pytest.approx(-0.21) and d["ci95"][1] < 0
    assert s["paired"]["p3-planning_only"]["navsim"]["pdms_v1"]["mean"] == pytest.approx(0.005)


def test_summary_refuses_a_core_policy_missing_from_a_seed_and_names_a_partial_ablation():
    runs = _runs()
    del runs[2]["p3"]["metrics"]["grpo/p3"]
    with pytest.raises(ValueError, match="grpo/p3"):
        summarize(runs, n_boot=10)
    runs = _runs()
    del runs[2]["planning_only"]  # an ablation not run for seed 2: summarized over seeds 0 and 1, and said so
    summary = summarize(runs, n_boot=10)
    assert summary["partial"] == {"grpo/planning_only": [0, 1]}
    cell = summary["policies"]["grpo/planning_only"]["nuscenes"]["stp3/l2_avg"]
    assert len(cell["per_seed"]) == 2
    assert "p3-planning_only" in summary["paired"]  # paired over the seeds both ran
    assert "partial" not in summarize(_runs(), n_boot=10)
    text = markdown(summary, [], "cmd")
    assert "`grpo/planning_only` ran for seeds [0, 1] only" in text
    assert "| grpo/planning_only (seeds [0, 1] only) |" in readme_block(summary, "cmd")


def test_a_policy_whose_answers_mostly_do_not_parse_is_flagged():
    """Its planning cells score the constant-velocity fallback: summary.md and the README say so, others are not
    flagged (above the bound flagged, at it not)."""
    runs = _runs()
    for seed, rate in zip((0, 1, 2), (0.9, 1.0, 0.6), strict=True):  # mean 0.833 on nuScenes
        runs[seed]["planning_only"]["metrics"]["grpo/planning_only"]["nuscenes"]["unparsable_rate"] = rate
    summary = summarize(runs, n_boot=10)
    line = "`grpo/planning_only` on nuscenes: 83.3% of answers unparsable"
    assert line in markdown(summary, [], "cmd") and line in readme_block(summary, "cmd")
    assert len(mostly_unparsable(summary)) == 1  # navsim and the other policies: not flagged
    for seed in (0, 1, 2):
        runs[seed]["planning_only"]["metrics"]["grpo/planning_only"]["nuscenes"]["unparsable_rate"] = 0.5
    assert mostly_unparsable(summarize(runs, n_boot=10)) == []
    assert "unparsable, so" not in markdown(summarize(_runs(), n_boot=10), [], "cmd")


def test_goals_report_met_missed_and_not_measured():
    checks = {c["goal"]: c["met"] for c in goals(summarize(_runs(), n_boot=200))}
    assert checks["P3-GRPO L2 lower than SFT (CI excludes 0)"] is True
    assert checks["SFT ST-P3 L2 avg below the ego-status MLP's"] is False
    assert checks["stretch: grpo/p3 L2 below constant velocity"] is False
    assert checks["P3-GRPO PDMS higher than SFT (CI excludes 0)"] is True


def test_a_no_kl_seed_without_a_logged_kl_is_not_read_as_zero():
    summary = summarize(_runs(), n_boot=50)
    kl = "no_kl: KL grows far beyond P3-GRPO's (>= 10x its peak)"
    p3 = {s: [{"step": 1.0, "kl": 0.001}, {"step": 2.0, "kl": 0.002}] for s in (0, 1, 2)}
    no_kl = {0: [{"step": 1.0, "reward/total": 1.0}], 1: [{"step": 1.0, "kl": 0.05}], 2: [{"step": 1.0, "kl": 0.08}]}
    check = next(c for c in goals(summary, {"p3": p3, "no_kl": no_kl}) if c["goal"] == kl)
    assert check["met"] is True  # seeds 1 and 2 measured it (>= 10x p3's peak); seed 0 did not log a KL
    assert "no_kl seeds [0]: no KL logged" in check["evidence"]
    no_kl[2] = [{"step": 1.0, "kl": 0.01}]
    assert next(c for c in goals(summary, {"p3": p3, "no_kl": no_kl}) if c["goal"] == kl)["met"] is False
    nothing = {s: [{"step": 1.0}] for s in (0, 1, 2)}
    assert next(c for c in goals(summary, {"p3": p3, "no_kl": nothing}) if c["goal"] == kl)["met"] is None


def test_write_report_reads_run_folders_and_writes_json_md_png(tmp_path):
    for seed, variants in _runs().items():
        for variant, run in variants.items():
            d = tmp_path / "runs" / f"seed{seed}" / variant
            d.mkdir(parents=True)
            (d / "evaluate.json").write_text(json.dumps(run["metrics"]))
            (d / "per_sample.json").write_text(json.dumps(run["rows"]))
            (d / "grpo_curve.csv").write_text("step,kl,reward/total,heldout/reward\n1,0.001,1.0,\n2,0.002,1.5,1.2\n")
    summary = write_report(tmp_path, seeds=[0, 1, 2], n_boot=100)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["policies"]["grpo/p3"]["nuscenes"]["stp3/l2_avg"]["mean"] == pytest.approx(0.815)
    assert summary["goals"] == on_disk["goals"]
    md = (tmp_path / "summary.md").read_text()
    assert "| grpo/p3 |" in md and "seeds [0, 1, 2]" in md
    assert (tmp_path / "reward.png").stat().st_size > 1000 and (tmp_path / "kl.png").stat().st_size > 1000
    with pytest.raises(FileNotFoundError, match="seeds"):
        write_report(tmp_path, seeds=[0, 1, 2, 3])


def test_readme_block_replaces_only_the_marked_section(tmp_path):
    from autodrive_p3.evaluation.report_reproduction import README_BEGIN, README_END, readme_block, update_readme

    summary = summarize(_runs(), n_boot=50)
    summary["goals"] = goals(summary)
    readme = tmp_path / "README.md"
    readme.write_text(f"# T\nintro\n{README_BEGIN}\nold table\n{README_END}\nafter\n")
    update_readme(readme, readme_block(summary, "python -m flows.reproduce --seeds 0 1 2"))
    text = readme.read_text()
    assert text.startswith("# T\nintro\n") and text.endswith("after\n") and "old table" not in text
    assert "| grpo/p3 | 0.815 [" in text and "seeds [0, 1, 2]" in text
    assert "SFT ST-P3 L2 avg below the ego-status MLP's" in text  # a missed goal is listed
    readme.write_text("no markers")
    with pytest.raises(ValueError, match="markers"):
        update_readme(readme, "x")
