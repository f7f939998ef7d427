"""One mode per chain at the command line: `autodrive-p3 evaluate --mode` against the folder's recorded mode."""

from __future__ import annotations

import pytest

from autodrive_p3.config import load_params
from autodrive_p3.data.store import write_samples
from autodrive_p3.evaluation.run import evaluate_model
from autodrive_p3.policy.trained_mode import ModeMismatchError, write_trained_mode
from tests.factories import REPO_ROOT, make_samples


@pytest.mark.parametrize(("trained", "asked"), [("detailed", "fast"), ("fast", "detailed")])
def test_a_prompt_mode_the_model_was_not_trained_in_is_refused_naming_the_keys(tmp_path, trained, asked):
    samples = tmp_path / "samples.parquet"
    write_samples(make_samples(tmp_path, "nuscenes", 2, "test"), samples)
    folder = tmp_path / "models" / "distill" / trained
    folder.mkdir(parents=True)
    (folder / "config.json").write_text("{}")  # refused before any weight is read
    write_trained_mode(folder, [trained], f"distill@{trained}")
    params = load_params(REPO_ROOT / "params.yaml")
    with pytest.raises(ModeMismatchError, match=rf"--mode is '{asked}', but .* {trained} mode \(distill@{trained}"):
        evaluate_model(str(folder), "nuscenes", samples, tmp_path / "out", params, mode=asked)
    assert not (tmp_path / "out").exists()
