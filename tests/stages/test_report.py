"""report stage: the paper's tables from a run's outputs, paper rows beside ours, "not run" for what did not run."""

from __future__ import annotations

import json

from stages import report
from tests.factories import tmp_params


def _run_outputs(root):
    nus = {"stp3/l2_1s": 0.5, "stp3/l2_2s": 1.0, "stp3/l2_3s": 1.5, "stp3/l2_avg": 1.0, "stp3/collision_avg": 0.25,
           "uniad/l2_avg": 1.2, "perception": 0.4, "prediction": 0.3, "unparsable_rate": 0.0}  # fmt: skip
    nav = {"pdms_v1": 0.61, "pdms_v1/nc": 0.9, "epdms_v2": 0.55, "epdms_v2_hpf": 0.6, "epdms_v2/ec": 0.7}
    ev = root / "reports/evaluate"
    ev.mkdir(parents=True, exist_ok=True)
    all_metrics = {m: {"nuscenes": nus, "navsim": nav} for m in ("sft", "grpo/p3", "constant_velocity")}
    (ev / "all_metrics.json").write_text(json.dumps(all_metrics))
    (ev / "timings.json").write_text(json.dumps({"grpo/p3": {"nuscenes": {"hz": 12.5}}}))
    g = root / "reports/grpo/p3"
    g.mkdir(parents=True, exist_ok=True)
    (g / "metrics.json").write_text(json.dumps({"steps": 2.0}))
    (g / "curve.csv").write_text(
        "step,kl,reward/total,reward/planning,loss\n1,0.001,3.5,0.2,0.1\n2,0.002,3.9,0.3,0.1\n"
    )


def test_report_tables_and_figures(tmp_path, monkeypatch):
    params = tmp_params(tmp_path, monkeypatch)
    _run_outputs(tmp_path)
    metrics = report.main(params)
    text = (tmp_path / "reports/paper/README.md").read_text()
    # the paper's published figures are beside ours, labelled
    assert "| paper (real data, Qwen2.5-VL-3B) Ours-Fast | paper | 0.16 | 0.31 | 0.56 | 0.34 |" in text
    assert "| ours (embedded world, tiny model): grpo/p3 | stp3 | 0.50 | 1.00 | 1.50 | 1.00 |" in text
    assert "| ours (embedded world, tiny model): grpo/p3 | 61.0 |" in text.replace(
        "90.0 | n/a | n/a | n/a | n/a | ", ""
    )
    # planning-only GRPO and the setting ablations did not run: "not run", never zeros
    row = next(line for line in text.splitlines() if line.startswith("| SFT + planning-only GRPO | ours"))
    assert row.count("not run") == 6 and "0.00" not in row
    assert (
        next(line for line in text.splitlines() if line.startswith("| group4 | 4 | yes | video | ours")).count(
            "not run"
        )
        == 8
    )
    # one figure per curve column of KL and the reward components; loss is not a reward component
    names = sorted(p.name for p in (tmp_path / "reports/paper/figures").iterdir())
    assert names == ["kl.png", "reward_planning.png", "reward_total.png"] and metrics["figures"] == 3.0
    assert "The register stage has not run." in text and "not run (python -m flows.reproduce)" in text
    runtime = (tmp_path / "reports/paper/runtime.md").read_text()
    assert "| fast | ours (embedded world, tiny model) (grpo/p3) | 1.00 | 0.25 | 12.5 |" in runtime
    assert "| detailed | ours (embedded world, tiny model) (grpo/p3) | not run | not run | not run |" in runtime
    assert "12.5" not in text  # wall clock stays out of the DVC-tracked page


def test_report_draws_the_sft_loss(tmp_path, monkeypatch):
    """The SFT curve is an image plot too (its CSV plot needed vega from a CDN); the figures folder is swapped in
    whole, no staging folder is left."""
    params = tmp_params(tmp_path, monkeypatch)
    _run_outputs(tmp_path)
    (tmp_path / "reports/sft").mkdir(parents=True)
    (tmp_path / "reports/sft/curve.csv").write_text("step,loss,learning_rate\n1,4.2,1e-4\n2,3.1,1e-4\n3,2.5,1e-4\n")
    metrics = report.main(params)
    figures = tmp_path / "reports/paper/figures"
    assert (figures / "sft_loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and metrics["figures"] == 4.0
    assert "![sft_loss](figures/sft_loss.png)" in (tmp_path / "reports/paper/README.md").read_text()
    assert sorted(p.name for p in (tmp_path / "reports/paper").iterdir() if p.name.startswith(".")) == []


def test_dvc_plots_show_needs_no_network(tmp_path, monkeypatch):
    """`dvc plots show` on the repository's dvc.yaml (real DVC 3.67): every plot is an image, so the page loads
    nothing from the network (a CSV plot, as sft's and grpo's were, pulls vega from a CDN: a blank page offline)."""
    import re
    import sys

    from tests.e2e.test_repro import fresh_repo

    repo = tmp_path / "repo"
    repo.mkdir()
    run = fresh_repo(repo)  # git holds reports/sft/curve.csv: with the CSV plot, the page would load vega
    params = tmp_params(repo, monkeypatch)
    _run_outputs(repo)
    report.main(params)
    assert (repo / "reports/paper/figures/kl.png").is_file()
    shown = run(sys.executable, "-m", "dvc", "plots", "show", "-o", str(tmp_path / "html"))
    assert shown.returncode == 0, shown.stdout[-2000:] + shown.stderr[-2000:]
    page = (tmp_path / "html" / "index.html").read_text()
    assert "kl.png" in page and "<img" in page
    assert not re.findall(r"https?://", page), re.findall(r"[^\"' ]*https?://[^\"' ]*", page)[:5]
