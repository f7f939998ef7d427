"""The one model-folder publisher: save on every rank, swap on rank 0, safetensors and config files only."""

from __future__ import annotations

from pathlib import Path

from autodrive_p3.training.publish import publish_model


class _Config:
    def save_pretrained(self, path):
        (Path(path) / "generation_config.json").write_text("{}")


class _Model:
    generation_config = _Config()


class _Accelerator:
    def __init__(self, log):
        self.log = log

    def wait_for_everyone(self):
        self.log.append("barrier")


class FakeTrainer:
    """What publish_model uses of a Trainer; ``save_model`` writes what the real one writes (a pickle too)."""

    def __init__(self, rank: int):
        self.rank, self.log, self.model = rank, [], _Model()
        self.accelerator = _Accelerator(self.log)

    def is_world_process_zero(self):
        return self.rank == 0

    def save_model(self, path):
        self.log.append("save")
        if self.rank == 0:
            Path(path).mkdir(parents=True, exist_ok=True)
            for name in ("model.safetensors", "config.json", "training_args.bin", "optimizer.pt"):
                (Path(path) / name).write_text("x")
            (Path(path) / "runs").mkdir()


class FakeProcessor:
    def save_pretrained(self, path):
        for name in ("tokenizer.json", "processor_config.json", "chat_template.jinja", "merges.txt"):
            (Path(path) / name).write_text("x")


def test_rank_zero_publishes_safetensors_and_configs_only(tmp_path):
    out = tmp_path / "models" / "sft"
    out.mkdir(parents=True)
    (out / "stale.safetensors").write_text("old")  # the previous folder is replaced whole
    trainer = FakeTrainer(rank=0)
    assert publish_model(trainer, FakeProcessor(), out) == out
    assert sorted(p.name for p in out.iterdir()) == [
        "chat_template.jinja",
        "config.json",
        "generation_config.json",
        "merges.txt",
        "model.safetensors",
        "processor_config.json",
        "tokenizer.json",
    ]  # no training_args.bin pickle, no optimizer state, no folders
    assert not list(tmp_path.glob("models/.sft*"))  # the temporary folder was swapped in


def test_other_ranks_join_the_save_but_never_swap(tmp_path):
    out = tmp_path / "sft"
    trainer = FakeTrainer(rank=1)
    publish_model(trainer, FakeProcessor(), out)
    assert trainer.log == ["barrier", "save", "barrier"]  # ZeRO-3 gathers the weights in save_model on every rank
    assert not out.exists()
