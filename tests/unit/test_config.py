"""Strict params loading: every kind of bad input names the file, the section and the key."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from autodrive_p3.config import CommonConfig, ConfigError, Params, from_dict, load_params

ROOT = Path(__file__).resolve().parents[2]


def _write(tmp_path: Path, data) -> Path:
    p = tmp_path / "params.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.fixture
def params_dict(repo_root):
    return yaml.safe_load((repo_root / "params.yaml").read_text())


def test_shipped_params_load(repo_root):
    params = load_params(repo_root / "params.yaml")
    assert isinstance(params, Params)
    assert params.common.seed >= 0


def test_every_params_section_has_a_dataclass(params_dict):
    assert set(params_dict) == {f.name for f in dataclasses.fields(Params)}


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d["common"].update(sedd=1), "common.sedd: unknown key"),  # typo in a key
        (lambda d: d["common"].pop("seed"), "common.seed: missing key"),  # key left out
        (lambda d: d["common"].update(seed="zero"), "common.seed: expected an integer"),  # wrong type
        (lambda d: d["common"].update(seed=True), "common.seed: expected an integer"),  # bool is not an int
        (lambda d: d["common"].update(seed=-1), "seed must be >= 0"),  # value rejected by __post_init__
        (lambda d: d.update(nonsense={}), "nonsense: unknown key"),  # unknown section
        (lambda d: d.pop("tracking"), "tracking: missing key"),  # missing section
        (lambda d: d.update(common=[1, 2]), "common: expected a mapping"),  # section of the wrong shape
        (lambda d: d["adaptive"].update(margin=1.5), "margin must be in [0, 1]"),  # a normalized reward
        (lambda d: d["adaptive"].update(think_fraction=-0.1), "think_fraction must be in"),  # a share
        (lambda d: d["sft"].update(history_dropout=1.0), "history_dropout must be in [0, 1)"),  # no history at all
        (lambda d: d["adaptive"]["grpo"].update(reward_weights=[1]), "grpo.reward_weights is set by the stage"),
        (lambda d: d["evaluate"].update(modes=["slow"]), "evaluate.modes[0]: expected one of"),  # a typo
        (lambda d: d["grpo"].update(ablations=["no_such"]), "ablations must name variants of grpo.variants"),
        # the root grpo stage and ablations/dvc.yaml's grpo@no_kl would both write models/grpo/no_kl
        (lambda d: (d["grpo"].update(variant="no_kl"), d["ablations"].update(run=["no_kl"])), "is grpo.variant"),
        # `grpo` stands for grpo/<grpo.variant>: naming that folder as well would evaluate one model twice
        (lambda d: d["evaluate"]["models"].append("grpo/p3"), "evaluate.models: 'grpo' is grpo/p3, which the list"),
        (lambda d: d["closed_loop"]["policies"].append("grpo/p3"), "closed_loop.policies: 'grpo' is grpo/p3"),
    ],
)
def test_bad_params_raise_naming_file_and_key(tmp_path, params_dict, mutate, message):
    mutate(params_dict)
    path = _write(tmp_path, params_dict)
    with pytest.raises(ConfigError) as e:
        load_params(path)
    assert str(path) in str(e.value)
    assert message in str(e.value)


@pytest.mark.parametrize("variant", ["p3", "no_kl"])
def test_grpo_names_the_model_the_grpo_stage_trains(tmp_path, params_dict, variant):
    """evaluate and closed_loop depend on models/grpo/${grpo.variant} (dvc.yaml): `-S grpo.variant=no_kl` alone must
    move what they score (they once kept naming grpo/p3: "grpo/p3: not a model folder")."""
    params_dict["grpo"]["variant"] = variant
    params = load_params(_write(tmp_path, params_dict))
    assert f"grpo/{variant}" in params.evaluate.models and "grpo" not in params.evaluate.models
    assert params.closed_loop.policies[-1] == f"grpo/{variant}"
    assert params.evaluate.models.index(f"grpo/{variant}") == params_dict["evaluate"]["models"].index("grpo")


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_params(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("common: [unclosed\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_params(bad)


def test_params_rewritten_by_dvc_exp_run_set_still_load(tmp_path):
    """`dvc exp run -S` rewrites params.yaml with DVC's own YAML writer (ruamel, YAML 1.2): it drops the quotes of
    `eval_strategy: "no"` and writes `1e-05` for a small float; both must read back as DVC reads them."""
    from dvc.utils.serialize import modify_yaml

    path = tmp_path / "params.yaml"
    path.write_text(ROOT.joinpath("params.yaml").read_text())
    with modify_yaml(path) as d:  # what `dvc exp run -S grpo.trainer.learning_rate=1e-05` does to the file
        d["grpo"]["trainer"]["learning_rate"] = 1e-05
    text = path.read_text()
    assert "eval_strategy: no " in text and "learning_rate: 1e-05" in text
    assert yaml.safe_load(text)["grpo"]["trainer"]["eval_strategy"] is False  # YAML 1.1 would misread it
    params = load_params(path)
    assert params.grpo.trainer["eval_strategy"] == "no" and params.grpo.trainer["learning_rate"] == 1e-05


def test_float_accepts_yaml_scientific_strings():
    @dataclasses.dataclass(frozen=True)
    class C:
        lr: float
        sizes: tuple[int, ...]

    c = from_dict(C, {"lr": "1e-6", "sizes": [1, 2]}, "opt")
    assert c.lr == 1e-6 and c.sizes == (1, 2)
    with pytest.raises(ConfigError, match=r"opt.sizes\[1\]: expected an integer"):
        from_dict(C, {"lr": 1, "sizes": [1, "x"]}, "opt")


def test_configs_are_frozen():
    cfg = from_dict(CommonConfig, {"seed": 0, "data_dir": "d", "models_dir": "m", "reports_dir": "r"}, "common")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed = 1
