"""P3-GRPO trainer on the tiny Qwen2.5-VL: the clip reaches the loss, params reach TRL, 2 steps train."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from datasets import Dataset

from autodrive_p3.config import load_params
from autodrive_p3.policy.tiny import save_tiny
from autodrive_p3.tracking import NullTracker
from autodrive_p3.training.grpo import CollapseDetector, VideoGRPOTrainer, build_grpo_trainer, has_video_part
from tests.factories import make_samples

TEXTS = ["<answer_planning>[[0.1, 2.3], [0.2, 4.6]]</answer_planning> go straight, a car ahead"] * 20
FAST = {"max_steps": 2, "max_completion_length": 6, "num_generations": 2, "per_device_train_batch_size": 4}


# Simple rewards of TRL's signature, named like the P3 components (the real ones live in autodrive_p3.rewards).
def format(completions, **kw):  # noqa: A001 - the component's name
    return [float("<" in c[0]["content"]) for c in completions]


def perception(completions, key_objects, **kw):
    return [float(sum(map(ord, c[0]["content"])) % 7) for c in completions]


def prediction(completions, **kw):
    return [float(sum(map(ord, c[0]["content"])) % 2) for c in completions]


def planning(completions, future, **kw):
    return [1.0 / (1.0 + len(c[0]["content"])) for c in completions]


REWARDS = [format, perception, prediction, planning]


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory):
    return save_tiny(tmp_path_factory.mktemp("sft"), TEXTS, load_params().model.tiny, seed=0)


@pytest.fixture(scope="module")
def rows(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    out = []
    for s in make_samples(root, "nuscenes", 2):
        text = f"Plan {s.sample_id}: {s.command}."
        prompt = [{"role": "user", "content": [{"type": "video"}, {"type": "text", "text": text}]}]
        out.append({**s.to_row(), "prompt": prompt})
    return root, out


def params_with(**trainer):
    p = load_params()
    grpo = dataclasses.replace(p.grpo, trainer={**p.grpo.trainer, **FAST, **trainer})
    return dataclasses.replace(p, grpo=grpo)


def make_trainer(tiny_dir, rows, tmp_path, variant="p3", callbacks=(), **trainer):
    root, data = rows
    return build_grpo_trainer(
        params_with(**trainer),
        variant,
        tiny_dir,
        Dataset.from_list(data),
        tmp_path / "out",
        reward_funcs=REWARDS,
        reward_weights=[1.0, 2.0, 2.0, 5.0],
        frames_root=root,
        callbacks=callbacks,
    )


def count_vision_calls(model, counts, key):
    def hook(module, inputs, output):
        counts[key + ("_grad" if torch.is_grad_enabled() else "_nograd")] += 1

    return model.model.visual.register_forward_hook(hook)


def test_rows_carry_a_video_part(rows):
    assert has_video_part(Dataset.from_list(rows[1])[0]["prompt"])  # also after HF datasets adds every key


def test_vision_tower_runs_with_gradients_in_a_training_step(tiny_dir, rows, tmp_path):
    from collections import Counter

    tr = make_trainer(tiny_dir, rows, tmp_path, max_steps=1)
    vision_before = {n: p.detach().clone() for n, p in tr.model.named_parameters() if n.startswith("model.visual.")}
    counts = Counter()
    count_vision_calls(tr.model, counts, "policy")
    count_vision_calls(tr.ref_model, counts, "ref")
    tr.train()
    assert counts["policy_grad"] >= 1  # the policy log-prob forward saw the clip, with gradients
    assert counts["ref_nograd"] >= 1  # so did the reference (KL term)
    after = dict(tr.model.named_parameters())
    assert any(not torch.equal(p, after[n]) for n, p in vision_before.items())  # and the step updated it


@pytest.mark.parametrize("variant", ["p3", "no_kl"])
def test_each_tower_call_encodes_a_groups_clip_once(tiny_dir, rows, tmp_path, variant):
    """4 completions per step, 2 prompts x group 2: every tower call of the rollout, the reference (or the no_kl
    probe) and the policy forward encodes 2 clips, not 4 (policy/shared_clips.py)."""
    tr = make_trainer(tiny_dir, rows, tmp_path, variant=variant, max_steps=1)
    clips, patches = [], 3 * 18 * 32  # patches of one 6-frame 448x252 clip
    for m in (tr.model, tr.ref_model, tr.kl_probe_model):
        if m is not None:
            m.model.visual.patch_embed.register_forward_hook(lambda mod, x, out: clips.append(x[0].shape[0] / patches))
    tr.train()
    assert len(clips) >= 3 and set(clips) == {2.0}


def test_clip_changes_the_policy_log_probs(tiny_dir, rows, tmp_path):
    # Same tokens with and without the clip's pixels: log-probs differ only if the pixels reach the forward.
    tr = make_trainer(tiny_dir, rows, tmp_path)
    root, data = rows
    inputs = [data[0]] * 2
    tr.model.eval()
    tr._clips = [(tuple(x["frames"]), tuple(x["image_size"])) for x in inputs]
    ids, _, fields = tr._tokenize_prompts([x["prompt"] for x in inputs])
    tr._clips = None
    x = torch.tensor(ids)
    mask = torch.ones_like(x)
    with torch.no_grad():
        tr._video = {k: fields[k] for k in ("pixel_values_videos", "video_grid_thw", "second_per_grid_ts")}
        with_clip, _, _ = tr._get_per_token_logps_and_entropies(tr.model, x, mask, 4)
        tr._video = {**tr._video, "pixel_values_videos": torch.zeros_like(tr._video["pixel_values_videos"])}
        blank, _, _ = tr._get_per_token_logps_and_entropies(tr.model, x, mask, 4)
    assert fields["video_grid_thw"].tolist() == [[3, 18, 32]] * 2  # 6 frames 448x252 unresized, 2 per group
    assert fields["second_per_grid_ts"].tolist() == [1.0, 1.0]  # 2 frames / 2 fps
    # the forwards' M-RoPE token types (rebuilt from the ids) are the processor's
    assert fields["mm_token_type_ids"][0] == [2 if t == tr._video_token_id else 0 for t in ids[0]]
    assert not torch.allclose(with_clip, blank)


def test_two_steps_change_parameters_and_log_every_component(tiny_dir, rows, tmp_path):
    from autodrive_p3.training.grpo import CurveCallback

    tracker = NullTracker()
    cb = CurveCallback(tracker, [f.__name__ for f in REWARDS], CollapseDetector(1.0, 0.5), log_checkpoints=True)
    tr = make_trainer(tiny_dir, rows, tmp_path, callbacks=[cb])
    before = {n: p.detach().clone() for n, p in tr.model.named_parameters()}
    tr.train()
    changed = [n for n, p in tr.model.named_parameters() if not torch.equal(before[n], p)]
    assert changed
    assert [r["step"] for r in cb.rows] == [1, 2]
    for key in ("reward/total", "kl", "completion_length", "clip_ratio", "frac_zero_std_groups", "parse_failures"):
        assert key in cb.rows[-1], key
    for name in ("format", "perception", "prediction", "planning"):
        assert f"reward/{name}" in cb.rows[-1], name
    assert tracker.artifacts  # checkpoints (save_steps 1) went to the tracker


def test_weights_and_group_size_reach_trl(tiny_dir, rows, tmp_path):
    tr = make_trainer(tiny_dir, rows, tmp_path, variant="w1117", num_generations=4)
    assert tr.reward_weights.tolist() == [1.0, 1.0, 1.0, 7.0]
    assert tr.num_generations == 4 and tr.args.num_generations == 4
    tr = make_trainer(tiny_dir, rows, tmp_path, variant="planning_only")
    assert tr.reward_weights.tolist() == [1.0, 0.0, 0.0, 5.0]
    assert isinstance(tr, VideoGRPOTrainer) and tr.beta == 0.01


def test_no_kl_builds_no_reference_model(tiny_dir, rows, tmp_path):
    tr = make_trainer(tiny_dir, rows, tmp_path, variant="no_kl")
    assert tr.beta == 0.0 and tr.ref_model is None


def test_no_kl_still_measures_the_kl_to_the_sft_model(tiny_dir, rows, tmp_path):
    # TRL logs no KL at beta 0; the frozen probe gives the collapse study its KL-vs-step curve, penalty-free.
    from autodrive_p3.training.grpo import CurveCallback

    cb = CurveCallback(NullTracker(), [f.__name__ for f in REWARDS], CollapseDetector(1.0, 0.5), log_checkpoints=False)
    tr = make_trainer(tiny_dir, rows, tmp_path, variant="no_kl", callbacks=[cb], max_steps=3)
    assert tr.ref_model is None and tr.kl_probe_model is not None
    assert not any(p.requires_grad for p in tr.kl_probe_model.parameters())
    tr.train()
    kl = [r["kl"] for r in cb.rows]
    assert len(kl) == 3
    assert kl[0] == pytest.approx(0.0, abs=1e-6)  # the first rollout is the reference's own model
    assert kl[-1] > 1e-6  # the unpenalised policy has moved away from it


def test_measure_kl_off_or_with_a_kl_term_builds_no_probe(tiny_dir, rows, tmp_path):
    p = params_with()
    off = dataclasses.replace(p, grpo=dataclasses.replace(p.grpo, measure_kl=False))
    root, data = rows
    tr = build_grpo_trainer(off, "no_kl", tiny_dir, Dataset.from_list(data), tmp_path / "o", list(REWARDS), [1.0] * 4)
    assert tr.kl_probe_model is None
    assert make_trainer(tiny_dir, rows, tmp_path).kl_probe_model is None  # beta 0.01: TRL's reference logs the KL


def test_video_pad_is_never_sampled(tiny_dir, rows, tmp_path):
    tr = make_trainer(tiny_dir, rows, tmp_path)
    assert tr.model.config.video_token_id in tr.generation_config.suppress_tokens


def test_plain_trl_drops_the_video_from_the_loss(tiny_dir, rows, tmp_path):
    # Why the subclass exists (TRL 1.20.0): a native video part reaches generate() but no log-prob forward.
    # If this starts failing, TRL carries videos itself: VideoGRPOTrainer can then shrink.
    from collections import Counter

    import trl

    from autodrive_p3.policy.model import load_policy

    root, data = rows
    native = [
        {
            "prompt": [
                {
                    "role": "user",
                    "content": [
                        {"type": "video", "video": [str(root / f) for f in x["frames"]]},
                        {"type": "text", "text": "Plan."},
                    ],
                }
            ]
        }
        for x in data
    ]
    model, processor = load_policy(tiny_dir)
    args = params_with(max_steps=1)
    tr = trl.GRPOTrainer(
        model=model,
        processing_class=processor,
        reward_funcs=[perception],
        args=trl.GRPOConfig(
            output_dir=str(tmp_path / "plain"),
            report_to=[],
            save_strategy="no",
            **{k: v for k, v in args.grpo.trainer.items() if k not in ("save_strategy",)},
        ),
        train_dataset=Dataset.from_list([{**n, "key_objects": [[]]} for n in native]),
    )
    counts = Counter()
    count_vision_calls(tr.model, counts, "policy")
    tr.train()
    assert counts["policy_nograd"] >= 1  # generation saw the clip
    assert counts["policy_grad"] == 0  # the loss did not


def test_buffered_batches_keep_each_clip_with_its_row(tiny_dir, rows, tmp_path):
    # Generation batch of 4 rows split over 2 accumulation steps, reused for 2 iterations (old log-probs computed):
    # after TRL's shuffle and split, every row's pixels must still be its own sample's clip.
    root, data = rows
    tr = make_trainer(
        tiny_dir,
        rows,
        tmp_path,
        max_steps=2,
        per_device_train_batch_size=2,
        gradient_accumulation_steps=2,
        num_iterations=2,
    )
    seen = []
    compute = tr._compute_loss

    def spy(model, inputs):
        seen.append(inputs)
        return compute(model, inputs)

    tr._compute_loss = spy
    tr.train()
    assert len(seen) == 4 and all("old_per_token_logps" in b for b in seen)
    by_id = {}
    for x in data:
        tr._clips = [(tuple(x["frames"]), tuple(x["image_size"]))]
        by_id[x["sample_id"]] = tr._tokenize_prompts([x["prompt"]])[2]["pixel_values_videos"]
    tr._clips = tr._video = None
    tok = tr.processing_class.tokenizer
    for batch in seen:
        for ids, mask, pixels in zip(
            batch["prompt_ids"], batch["prompt_mask"], batch["pixel_values_videos"], strict=True
        ):
            text = tok.decode(ids[mask.bool()])
            (sid,) = [k for k in by_id if k in text]
            assert torch.equal(pixels, by_id[sid]), sid


def test_default_rewards_are_the_p3_rewards_with_params_weights(tiny_dir, rows, tmp_path):
    root, data = rows
    params = params_with()
    tr = build_grpo_trainer(
        params, "planning_only", tiny_dir, Dataset.from_list(data), tmp_path / "o", frames_root=root
    )
    assert tr.reward_func_names == ["format", "perception", "prediction", "planning"]
    w = params.rewards.weights
    assert tr.reward_weights.tolist() == [w.format, 0.0, 0.0, w.planning]  # the variant zeroes two components


def test_the_pdms_term_scores_in_grpo_pdms_workers_spawned_processes():
    import dataclasses

    from autodrive_p3.config import load_params
    from autodrive_p3.training.grpo import params_rewards
    from tests.conftest import REPO_ROOT

    params = load_params(REPO_ROOT / "params.yaml")
    params = dataclasses.replace(params, grpo=dataclasses.replace(params.grpo, pdms_workers=3))
    funcs, weights = params_rewards(params, pdms_cases={"c1": {"token": "c1"}})
    pdms = {f.__name__: f for f in funcs}["pdms"]
    assert pdms.processes == 3 and len(weights) == len(funcs)  # one pool: metrics.pdms_pool (spawn), no fork


def test_zero_completion_length_is_derived_from_the_train_answers(tiny_dir, rows, tmp_path):
    from autodrive_p3.policy.budget import sample_budget
    from autodrive_p3.types import Sample

    tr = make_trainer(tiny_dir, rows, tmp_path, max_completion_length=0)
    samples = [Sample.from_row(r) for r in rows[1]]
    assert tr.args.max_completion_length == sample_budget(tr.processing_class.tokenizer, samples, "fast") > 6


def test_curve_keeps_held_out_rewards_logged_during_training_only():
    from types import SimpleNamespace

    from autodrive_p3.tracking import NullTracker
    from autodrive_p3.training.grpo import CollapseDetector, CurveCallback

    cb = CurveCallback(NullTracker(), ["format"], CollapseDetector(1.0, 0.5), log_checkpoints=False)
    at = SimpleNamespace
    cb.on_log(None, at(global_step=0), None, logs={"eval_reward": 1.0})  # before training: metrics, not curve
    cb.on_train_begin(None, at(global_step=0), None)
    cb.on_log(None, at(global_step=1), None, logs={"reward": 2.0, "rewards/format/mean": 1.0})
    cb.on_log(None, at(global_step=1), None, logs={"eval_reward": 1.5, "eval_rewards/format/mean": 0.9})
    cb.on_log(None, at(global_step=2), None, logs={"eval_reward": 1.7})
    cb.on_train_end(None, at(global_step=2), None)
    cb.on_log(None, at(global_step=2), None, logs={"eval_reward": 9.0})  # after training: metrics, not curve
    assert [r["step"] for r in cb.rows] == [1, 2]
    assert cb.rows[0]["reward/total"] == 2.0 and cb.rows[0]["heldout/reward"] == 1.5
    assert cb.rows[0]["heldout/format"] == 0.9 and cb.rows[1] == {"step": 2, "heldout/reward": 1.7}
