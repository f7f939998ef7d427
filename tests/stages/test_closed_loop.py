"""closed_loop stage on fixture data: a model folder (the untrained base) drives beside the expert and the
baselines; the DVC metric, the table, the GIFs; ``autodrive-p3 drive`` gives the stage's numbers."""

from __future__ import annotations

import dataclasses
import json

import yaml
from PIL import Image

from autodrive_p3.cli import main as cli
from autodrive_p3.config import to_dict
from stages import base_model, closed_loop
from tests.factories import tmp_params, write_fixture


def test_closed_loop_stage_and_drive_command(tmp_path, monkeypatch, capsys):
    params = tmp_params(tmp_path, monkeypatch)
    cfg = dataclasses.replace(
        params.closed_loop, episodes=1, duration_s=4.0, policies=("expert", "constant_velocity", "ego_mlp", "base")
    )
    ev = dataclasses.replace(
        params.evaluate,
        generation=dataclasses.replace(params.evaluate.generation, max_new_tokens=4),
        ego_mlp=dataclasses.replace(params.evaluate.ego_mlp, epochs=20),
    )
    params = dataclasses.replace(params, closed_loop=cfg, evaluate=ev)
    write_fixture(tmp_path, n_train=3, n_test=1)
    base_model.main(params)
    flat = closed_loop.main(params)
    out = tmp_path / "reports" / "closed_loop"
    report = json.loads((out / "metrics.json").read_text())
    assert set(report) == set(cfg.policies)
    assert flat["expert.driving_score"] == report["expert"]["driving_score"] >= 0.95
    # 4 new tokens cannot make a six-tag answer: the base model falls back to constant velocity every time
    full = json.loads((out / "all_metrics.json").read_text())
    assert report["base"]["unparsable_rate"] == 1.0 and full["base"]["decisions"] == 8 and len(report["base"]) == 12
    assert report["base"]["driving_score"] == report["constant_velocity"]["driving_score"]
    for key in ("driving_score", "route_completion", "collisions_per_km", "red_light_violations", "offroad_rate",
                "episodes"):  # fmt: skip
        assert key in report["constant_velocity"]
    table = (out / "closed_loop.md").read_text()
    assert all(f"| {name} |" in table for name in report)
    gif = Image.open(out / "gifs" / "base_e0000.gif")
    assert gif.n_frames == 11 and gif.size == (672, 168 + 375)  # camera above the BEV, one frame per 0.5 s
    timings = json.loads((out / "timings.json").read_text())
    assert timings["base"]["policy_wall_s"] > 0 and "wall_s" not in report["base"]
    assert not (out / ".frames").exists()
    episodes = json.loads((out / "episodes.json").read_text())
    assert [r["policy"] for r in episodes] == list(cfg.policies)

    # the command, on the same params, drives the same episodes to the same numbers
    path = tmp_path / "cl.yaml"
    path.write_text(yaml.safe_dump(json.loads(json.dumps(to_dict(params)))))
    capsys.readouterr()
    assert cli(["drive", "constant_velocity", "--params", str(path), "--out", str(tmp_path / "cli")]) == 0
    assert json.loads(capsys.readouterr().out) == {"constant_velocity": full["constant_velocity"]}
    assert cli(["drive", "expert", "--params", str(path), "--out", str(tmp_path / "cli"), "--episodes", "0"]) == 2
