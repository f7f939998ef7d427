"""P3-GRPO on TRL's ``GRPOTrainer``, with the driving clip reaching the loss.

**Why a subclass.** TRL 1.20.0 handles ``image`` prompt parts end to end, but not ``video`` parts: a video in the
chat is encoded by ``apply_chat_template`` and passed to ``generate``, yet ``_generate_and_score_completions``
builds the log-prob forward inputs from images only, so the policy and reference forwards see ``<|video_pad|>``
embeddings and no pixels. GRPO then trains a blind policy without any error (measured on the installed version:
0 vision-tower calls with gradients in a training step; ``tests/unit/training/test_grpo.py`` keeps it measured).
:class:`VideoGRPOTrainer` keeps TRL's algorithm untouched and only carries the clip:

* ``_tokenize_prompts`` renders each prompt with the chat template and encodes it with its clip through the real
  Qwen2.5-VL processor with ``data.prompts.video_kwargs`` (the clip semantics of SFT and evaluation: frames
  unresized, 2 fps metadata so ``second_per_grid_ts`` = 2 frames / 2 fps = 1 s); a group's rows share one encoding;
* ``_get_per_token_logps_and_entropies`` adds ``pixel_values_videos``, ``video_grid_thw``,
  ``second_per_grid_ts`` and ``mm_token_type_ids`` (M-RoPE needs it) to every forward, chunk by chunk, for the
  old-policy, reference and policy (with gradients) log-probs;
* the generation batch keeps ``pixel_values_videos`` as one tensor per row, so TRL's shuffle and split of the
  buffered batch move each clip with its completion;
* ``<|video_pad|>`` is suppressed in sampling (TRL suppresses only the image pad): a sampled pad token would not
  match the clip's features.

Dataset rows (one per prompt): ``prompt`` (chat messages whose user turn holds one ``{"type": "video"}`` part),
``frames`` (paths of the clip, oldest first, relative to ``frames_root``) and ``image_size`` ([W, H]), plus the
Sample columns the rewards read. The paper's video semantics: 6 frames (nuScenes, 448x252) or 4 stitched frames
(NAVSIM, 672x168) at 2 fps. Rows without ``frames`` (the image-only ablation: an ``image`` column and an
``{"type": "image"}`` part) take TRL's own image path unchanged.

vLLM rollouts (``use_vllm``): TRL's vLLM client sends images only, so a video prompt with ``use_vllm`` is refused
with a clear error instead of sampling blind completions; the image-only variant can use vLLM (docs/grpo.md).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
import trl
from PIL import Image
from transformers import TrainerCallback
from trl.trainer.utils import RepeatSampler

from autodrive_p3.config import Params
from autodrive_p3.data.prompts import messages, video_kwargs
from autodrive_p3.policy.shared_clips import share_repeated_clips
from autodrive_p3.training.resume import ExactResumeMixin
from autodrive_p3.training.settings import process_group_settings


class GRPODataError(ValueError):
    """A GRPO dataset row cannot be encoded (missing frame, wrong size); the message names the file."""


def load_clip(frames: Sequence[str], image_size: Sequence[int], root: Path) -> list[Image.Image]:
    """The clip's frames as RGB images; each must be ``image_size`` [W, H]."""
    out = []
    for rel in frames:
        path = root / rel
        try:
            with Image.open(path) as im:
                frame = im.convert("RGB")
        except OSError as e:
            raise GRPODataError(f"{path}: frame unreadable ({e})") from e
        if frame.size != tuple(image_size):
            raise GRPODataError(f"{path}: frame is {frame.size}, the row's image_size is {list(image_size)}")
        out.append(frame)
    return out


def has_video_part(prompt: Sequence[dict[str, Any]]) -> bool:
    """Whether a chat prompt holds a video part (HF datasets give every part every key, so test ``type``)."""
    return any(
        isinstance(m.get("content"), list) and any(p.get("type") == "video" for p in m["content"]) for m in prompt
    )


class EpochSeededRepeatSampler(RepeatSampler):
    """TRL's ``RepeatSampler`` whose shuffle depends on (seed, epoch) only.

    TRL seeds one generator at construction and draws each epoch's permutation from it in turn; a resumed run
    builds a fresh sampler, so its epoch k got epoch 0's order and the rollouts (and the weights) differed from an
    uninterrupted run. The Trainer calls ``set_epoch`` at every epoch start, resumed or not.
    """

    def set_epoch(self, epoch: int) -> None:
        if self.shuffle and self.seed is not None:
            self.generator.manual_seed(self.seed + epoch)


class _WithInputs:
    """Calls ``model`` with extra keyword inputs: the clip tensors of one log-prob chunk."""

    def __init__(self, model: Any, extra: dict[str, Any]) -> None:
        self.model, self.extra = model, extra

    def __call__(self, **kwargs: Any) -> Any:
        return self.model(**kwargs, **self.extra)


class VideoGRPOTrainer(ExactResumeMixin, trl.GRPOTrainer):
    """``trl.GRPOTrainer`` whose prompts carry a driving clip as a video part (see the module docstring)."""

    def __init__(
        self, *args: Any, frames_root: str | Path = ".", kl_probe: str | Path | None = None, **kwargs: Any
    ) -> None:
        super().__init__(*args, **kwargs)
        self.frames_root = Path(frames_root)
        # beta 0 builds no reference in TRL, so nothing logs a KL; ``kl_probe`` (the SFT folder) loads a frozen
        # reference that only measures it: the no-KL study's KL-vs-step curve, with no penalty in the loss.
        self.kl_probe_model = None
        if kl_probe is not None and self.beta == 0.0:
            self.kl_probe_model = self._frozen_reference(kl_probe)
        # a group's completions share one clip: each vision-tower call encodes it once (policy/shared_clips.py)
        for m in (self.model, self.ref_model, self.kl_probe_model):
            if m is not None:
                share_repeated_clips(m)
        self._video_token_id = self.model.config.video_token_id
        self._clips: list[tuple[tuple[str, ...], tuple[int, int]]] | None = None  # the batch's clips, row order
        self._video: dict[str, torch.Tensor] | None = None  # clip tensors of the forwards in flight
        if not self.use_vllm:
            suppress = list(self.generation_kwargs.get("suppress_tokens") or [])
            if self._video_token_id not in suppress:
                suppress.append(self._video_token_id)
            self.generation_kwargs["suppress_tokens"] = suppress
            self.generation_config.suppress_tokens = suppress

    def _frozen_reference(self, model_dir: str | Path) -> torch.nn.Module:
        from trl.models import prepare_deepspeed
        from trl.trainer.utils import add_fused_lm_head

        from autodrive_p3.policy.model import load_policy

        ref = load_policy(model_dir)[0].to(self.model.dtype)
        ref.eval().requires_grad_(False)
        # the log-prob forward TRL gives its own reference (log-probs at the rollout temperature, no full logits)
        add_fused_lm_head(ref, temperature=self.temperature, cast_lm_head_to_fp32=self.args.cast_lm_head_to_fp32)
        if self.is_deepspeed_enabled:
            return prepare_deepspeed(ref, self.accelerator)
        return self.accelerator.prepare_model(ref, evaluation_mode=True)

    def _probe_kl(self, out: dict[str, Any]) -> None:
        """Log TRL's KL estimate (k3, masked mean over completion tokens) of the batch to the frozen reference."""
        ids = torch.cat([out["prompt_ids"], out["completion_ids"]], dim=1)
        mask = torch.cat([out["prompt_mask"], out["completion_mask"]], dim=1)
        keep = out["completion_ids"].size(1)
        kw = {k: out[k] for k in ("pixel_values", "image_grid_thw", "num_images", "mm_token_type_ids") if k in out}
        mode = "train" if self.model.training else "eval"
        with torch.no_grad():
            policy = self._get_per_token_logps_and_entropies(self.model, ids, mask, keep, **kw)[0]
            ref = self._get_per_token_logps_and_entropies(self.kl_probe_model, ids, mask, keep, **kw)[0]
        d = ref - policy
        per_token = torch.exp(d) - d - 1
        m = out["completion_mask"].to(per_token.dtype)
        totals = self.accelerator.reduce(torch.stack([(per_token * m).sum(), m.sum()]), reduction="sum")
        self._metrics[mode]["kl"].append((totals[0] / totals[1].clamp(min=1.0)).item())

    def _get_train_sampler(self, dataset=None):
        s = super()._get_train_sampler(dataset)
        return EpochSeededRepeatSampler(
            s.data_source, s.mini_repeat_count, s.batch_size, s.repeat_count, s.shuffle, s.seed
        )

    # -- generation batch: encode the clips with the prompts, keep them per row ---------------------------------------
    def _generate_and_score_completions(self, inputs: list[dict[str, Any]]) -> dict[str, Any]:
        if "frames" not in inputs[0] or not has_video_part(inputs[0]["prompt"]):
            out = super()._generate_and_score_completions(inputs)
            if self.kl_probe_model is not None:
                self._probe_kl(out)
            return out
        if self.use_vllm:
            raise NotImplementedError(
                "use_vllm with video prompts: TRL's vLLM client sends images only, the clip would be dropped from "
                "rollouts. Use HF generation (use_vllm: false) or the image_only variant (docs/grpo.md)."
            )
        self._clips = [(tuple(x["frames"]), tuple(x["image_size"])) for x in inputs]
        try:
            out = super()._generate_and_score_completions(inputs)
            video = self._video
            if self.kl_probe_model is not None:
                self._probe_kl(out)  # the clip forwards read self._video, still set here
        finally:
            self._clips = self._video = None
        rows = video["video_grid_thw"].prod(-1).tolist()
        # One tensor per row: TRL's shuffle / split of the buffered batch then moves each clip with its completion.
        out["pixel_values_videos"] = list(torch.split(video["pixel_values_videos"], rows))
        out["video_grid_thw"] = video["video_grid_thw"]
        out["second_per_grid_ts"] = video["second_per_grid_ts"]
        return out

    def _tokenize_prompts(self, prompts: list):
        if self._clips is None:
            return super()._tokenize_prompts(prompts)
        proc = self.processing_class
        texts = [
            proc.apply_chat_template(
                p,
                chat_template=self.chat_template,
                add_generation_prompt=True,
                tokenize=False,
                **self.chat_template_kwargs,
            )
            for p in prompts
        ]
        cache: dict[tuple, dict[str, torch.Tensor]] = {}  # a group's rows share one prompt: encode it once
        encoded = []
        for text, (frames, size) in zip(texts, self._clips, strict=True):
            key = (text, frames, size)
            if key not in cache:
                clip = load_clip(frames, size, self.frames_root)
                # data.prompts.video_kwargs: the clip semantics SFT and evaluation use (2 fps, unresized frames)
                enc = proc(text=[text], videos=[clip], videos_kwargs=video_kwargs([clip]), return_tensors="pt")
                cache[key] = enc
            encoded.append(cache[key])
        device = self.accelerator.device
        self._video = {
            "pixel_values_videos": torch.cat([e["pixel_values_videos"] for e in encoded]).to(device),
            "video_grid_thw": torch.cat([e["video_grid_thw"] for e in encoded]).to(device),
            "second_per_grid_ts": torch.cat([torch.as_tensor(e["second_per_grid_ts"]) for e in encoded]).to(device),
        }
        prompt_ids = [e["input_ids"][0].tolist() for e in encoded]
        fields = {
            **self._video,
            "mm_token_type_ids": [e["mm_token_type_ids"][0].tolist() for e in encoded],  # left-padded by TRL
        }
        return prompt_ids, None, fields

    # -- every log-prob forward (old policy, reference, policy with gradients) sees the clip --------------------------
    def _compute_loss(self, model, inputs):
        if "pixel_values_videos" not in inputs:
            return super()._compute_loss(model, inputs)
        pv = inputs["pixel_values_videos"]
        self._video = {
            "pixel_values_videos": torch.cat(pv) if isinstance(pv, list) else pv,
            "video_grid_thw": inputs["video_grid_thw"],
            "second_per_grid_ts": inputs["second_per_grid_ts"],
        }
        try:
            return super()._compute_loss(model, inputs)
        finally:
            self._video = None

    def _get_per_token_logps_and_entropies(
        self, model, input_ids, attention_mask, logits_to_keep, batch_size=None, **kw
    ):
        video = self._video
        if video is None:
            return super()._get_per_token_logps_and_entropies(
                model, input_ids, attention_mask, logits_to_keep, batch_size=batch_size, **kw
            )
        n = input_ids.size(0)
        if video["video_grid_thw"].size(0) != n:
            raise ValueError(f"{video['video_grid_thw'].size(0)} clips for {n} sequences (one clip per row expected)")
        batch_size = batch_size or n
        cum = [0, *video["video_grid_thw"].prod(-1).cumsum(0).tolist()]
        sampling_mask = kw.pop("sampling_mask", None)
        logps, entropies, aux = [], [], []
        for start in range(0, n, batch_size):
            end = min(start + batch_size, n)
            ids = input_ids[start:end]
            extra = {
                "pixel_values_videos": video["pixel_values_videos"][cum[start] : cum[end]],
                "video_grid_thw": video["video_grid_thw"][start:end],
                "second_per_grid_ts": video["second_per_grid_ts"][start:end],
                # 2 = video token (Qwen2.5-VL's M-RoPE reads it); completions cannot hold one (suppressed)
                "mm_token_type_ids": (ids == self._video_token_id).long() * 2,
            }
            lp, ent, ax = super()._get_per_token_logps_and_entropies(
                _WithInputs(model, extra),
                ids,
                attention_mask[start:end],
                logits_to_keep,
                batch_size=end - start,
                sampling_mask=None if sampling_mask is None else sampling_mask[start:end],
                **kw,
            )
            logps.append(lp)
            entropies.append(ent)
            aux.append(ax)
        return (
            torch.cat(logps),
            None if entropies[0] is None else torch.cat(entropies),
            None if aux[0] is None else torch.stack(aux).mean(),
        )


# ---------------------------------------------------------------------------------------------------------------------
# Per-step curves and collapse detection
# ---------------------------------------------------------------------------------------------------------------------

# TRL log key -> our curve name (reward components are added per reward function name).
CURVE_KEYS = {
    "reward": "reward/total",
    "reward_std": "reward/std",
    "kl": "kl",
    "completions/mean_length": "completion_length",
    "completions/clipped_ratio": "truncated_ratio",
    "clip_ratio/region_mean": "clip_ratio",
    "frac_reward_zero_std": "frac_zero_std_groups",
    "loss": "loss",
    "entropy": "entropy",
    "grad_norm": "grad_norm",
    "learning_rate": "learning_rate",
}


def _is_eval_component(key: str) -> bool:
    return key.startswith("eval_rewards/") and key.endswith("/mean")


def held_out_row(logs: dict[str, Any]) -> dict[str, float]:
    """``heldout/reward`` and ``heldout/<component>`` from one TRL evaluation log (None components left out).

    >>> held_out_row({"eval_reward": 3.0, "eval_rewards/format/mean": 1.0, "eval_rewards/pdms/mean": None})
    {'heldout/reward': 3.0, 'heldout/format': 1.0}
    """
    held = {"heldout/reward": float(logs["eval_reward"])}
    parts = {k: v for k, v in logs.items() if _is_eval_component(k) and v is not None}
    held.update({f"heldout/{k.split('/')[1]}": float(v) for k, v in parts.items()})
    return held


def curve_row(logs: dict[str, float], reward_names: Sequence[str]) -> dict[str, float]:
    """Our per-step curve values from one TRL log dict; ``parse_failures`` = 1 - mean format reward.

    >>> curve_row({"reward": 2.0, "kl": 0.1, "rewards/format/mean": 0.75}, ["format"])
    {'reward/total': 2.0, 'kl': 0.1, 'reward/format': 0.75, 'parse_failures': 0.25}
    >>> curve_row({"reward": 2.0, "rewards/pdms/mean": None}, ["pdms"])  # no NAVSIM row in the batch
    {'reward/total': 2.0}
    """
    # TRL logs None for a reward no row of the batch scored (the PDMS term of an all-nuScenes batch): left out
    row = {CURVE_KEYS[k]: float(v) for k, v in logs.items() if k in CURVE_KEYS and v is not None}
    for name in reward_names:
        key = f"rewards/{name}/mean"
        if logs.get(key) is not None:
            row[f"reward/{name}"] = float(logs[key])
    if "rewards/format/mean" in logs:
        row["parse_failures"] = 1.0 - float(logs["rewards/format/mean"])
    return row


@dataclasses.dataclass
class CollapseDetector:
    """Flags a collapse (the no-KL study) without stopping the run: KL above ``max_kl``, or the reward's running
    mean (over ``window`` steps) falling ``drop`` (a fraction) below its best. ``step`` is the first flagged step.

    >>> d = CollapseDetector(max_kl=1.0, drop=0.5, window=1)
    >>> [d.update(s, {"reward/total": r, "kl": 0.0}) for s, r in enumerate([4.0, 3.0, 1.0])]
    [False, False, True]
    >>> d.step
    2
    """

    max_kl: float
    drop: float
    window: int = 3
    step: int | None = None
    best: float = -math.inf
    history: list[float] = dataclasses.field(default_factory=list)

    def update(self, step: int, row: dict[str, float]) -> bool:
        if "reward/total" in row:
            self.history.append(row["reward/total"])
        running = sum(self.history[-self.window :]) / len(self.history[-self.window :]) if self.history else 0.0
        collapsed = row.get("kl", 0.0) > self.max_kl or (
            self.best > 0 and len(self.history) >= self.window and running < (1 - self.drop) * self.best
        )
        if self.history and len(self.history) >= self.window:
            self.best = max(self.best, running)
        if collapsed and self.step is None:
            self.step = step
        return collapsed


class CurveCallback(TrainerCallback):
    """Each TRL log -> ``tracker.log_metrics(step=global_step)`` and one row of ``rows``; flags collapse; logs each
    saved checkpoint folder as an MLflow artifact when ``log_checkpoints``."""

    def __init__(self, tracker: Any, reward_names: Sequence[str], detector: CollapseDetector, log_checkpoints: bool):
        self.tracker, self.reward_names, self.detector = tracker, list(reward_names), detector
        self.log_checkpoints = log_checkpoints
        self.rows: list[dict[str, float]] = []
        self.training = False  # held-out evaluations inside trainer.train() go into the curve

    def on_train_begin(self, args, state, control, **kwargs):
        self.training = True

    def on_train_end(self, args, state, control, **kwargs):
        self.training = False

    def on_log(self, args, state, control, logs=None, **kwargs):
        logs = logs or {}
        if "eval_reward" in logs:  # held-out evaluation: the curve keeps those during training (eval_strategy: steps)
            if not self.training:
                return  # before / after training: the stage reports those as before/* and after/*
            held = held_out_row(logs)
            self.tracker.log_metrics(held, step=state.global_step)
            if self.rows and self.rows[-1]["step"] == state.global_step:
                self.rows[-1].update(held)
            else:
                self.rows.append({"step": state.global_step, **held})
            return
        row = curve_row(logs, self.reward_names)
        if "reward/total" not in row:  # the end-of-training summary log
            return
        row["collapsed"] = float(self.detector.update(state.global_step, row))
        self.tracker.log_metrics(row, step=state.global_step)
        self.rows.append({"step": state.global_step, **row})

    def on_save(self, args, state, control, **kwargs):
        ckpt = Path(args.output_dir) / f"checkpoint-{state.global_step}"
        if self.log_checkpoints and ckpt.is_dir():
            self.tracker.log_artifact(ckpt, f"checkpoints/{ckpt.name}")


# ---------------------------------------------------------------------------------------------------------------------
# Building the trainer from params
# ---------------------------------------------------------------------------------------------------------------------


def variant_weights(
    reward_funcs: Sequence[Callable], weights: Sequence[float], overrides: dict[str, float]
) -> list[float]:
    """``weights`` with a variant's overrides applied by reward name (``__name__``); unknown names raise.

    >>> def format(completions, **kw): ...
    >>> def planning(completions, **kw): ...
    >>> variant_weights([format, planning], [1.0, 5.0], {"planning": 7.0})
    [1.0, 7.0]
    """
    names = [f.__name__ for f in reward_funcs]
    unknown = set(overrides) - set(names)
    if unknown:
        raise ValueError(f"weight override for {sorted(unknown)}, but the rewards are {names}")
    return [float(overrides.get(n, w)) for n, w in zip(names, weights, strict=True)]


def params_rewards(params: Params, pdms_cases: dict[str, dict] | None = None) -> tuple[list[Callable], list[float]]:
    """The P3 rewards and their weights from ``params.rewards`` (``autodrive_p3.rewards``, owned by P3-05); the
    PDMS term (NAVSIM, with ``pdms_cases``) scores a batch's trajectories in ``grpo.pdms_workers`` processes."""
    from autodrive_p3.rewards import build_rewards

    return build_rewards(params.rewards, pdms_cases=pdms_cases, pdms_processes=params.grpo.pdms_workers)


def grpo_args(
    params: Params,
    variant: str,
    output_dir: str | Path,
    reward_weights: Sequence[float],
    completion_budget: int | None = None,
) -> trl.GRPOConfig:
    """``trl.GRPOConfig`` from ``grpo.trainer`` (+ the variant's trainer overrides): TRL's own checks run here.

    ``max_completion_length: 0`` means derived from the data: it becomes ``completion_budget``
    (:func:`autodrive_p3.policy.budget.sample_budget` of the train answers), which must then be given.
    """
    trainer = dict(params.grpo.resolve(variant).trainer)
    if trainer.get("max_completion_length") == 0:
        if not completion_budget:
            raise ValueError("grpo.trainer.max_completion_length is 0 (derived) but no completion budget was given")
        trainer["max_completion_length"] = completion_budget
    return trl.GRPOConfig(
        output_dir=str(output_dir),
        seed=params.common.seed,
        report_to=[],  # MLflow goes through autodrive_p3.tracking (CurveCallback)
        remove_unused_columns=False,  # the rewards read the Sample columns
        reward_weights=list(reward_weights),
        **{**process_group_settings(), **trainer},  # a CUDA-less multi-process launch: gloo
    )


def build_grpo_trainer(
    params: Params,
    variant: str,
    model_dir: str | Path,
    train_dataset: Any,
    output_dir: str | Path,
    reward_funcs: Sequence[Callable] | None = None,
    reward_weights: Sequence[float] | None = None,
    eval_dataset: Any = None,
    callbacks: Sequence[TrainerCallback] = (),
    frames_root: str | Path = ".",
    pdms_cases: dict[str, dict] | None = None,
    budget_samples: Sequence[Any] | None = None,
) -> VideoGRPOTrainer:
    """The P3-GRPO trainer of ``variant``, starting from (and, with beta > 0, anchored to) ``model_dir``.

    Rewards default to ``autodrive_p3.rewards`` with ``params.rewards`` weights; the variant's weight overrides
    apply by reward name either way. The reference model (KL term) is built by TRL from ``model_dir``; beta 0
    builds none (then ``grpo.measure_kl`` loads a frozen copy that logs the KL without a penalty).
    ``max_completion_length: 0`` is derived from ``budget_samples``' answers (default: the train
    rows) in the model's tokenizer.
    """
    from autodrive_p3.policy.budget import sample_budget
    from autodrive_p3.policy.model import load_policy
    from autodrive_p3.policy.trained_mode import resolve_mode
    from autodrive_p3.types import Sample

    if reward_funcs is None:
        reward_funcs, reward_weights = params_rewards(params, pdms_cases)
    if reward_weights is None:
        reward_weights = [1.0] * len(reward_funcs)
    weights = variant_weights(reward_funcs, reward_weights, params.grpo.resolve(variant).weights)
    model, processor = load_policy(model_dir)
    budget = None
    if params.grpo.resolve(variant).trainer.get("max_completion_length") == 0:
        if budget_samples is None:
            budget_samples = [Sample.from_row(r) for r in train_dataset]
        mode = resolve_mode(model_dir, params.grpo.mode, "grpo.mode", default=params.sft.mode)  # auto: the folder's
        budget = sample_budget(processor.tokenizer, budget_samples, mode)
    args = grpo_args(params, variant, output_dir, weights, budget)
    processor.tokenizer.padding_side = "left"
    return VideoGRPOTrainer(
        model=model,
        processing_class=processor,
        reward_funcs=list(reward_funcs),
        args=args,
        train_dataset=train_dataset,
        eval_dataset=eval_dataset,
        callbacks=list(callbacks),
        frames_root=frames_root,
        kl_probe=model_dir if params.grpo.measure_kl else None,
    )


def grpo_rows(
    samples: Sequence[Any], mode: str, history: bool = True, video: bool = True, root: str | Path = "."
) -> list[dict[str, Any]]:
    """GRPO dataset rows: the Sample columns (the rewards read them) plus ``prompt`` (``data.prompts``' messages).

    ``history=False`` empties the prompt's history trajectory (the no-history ablation); ``video=False`` swaps the
    clip for its last frame as one image (the image-only ablation): an ``{"type": "image"}`` part and an ``image``
    column, which TRL's own image path carries.
    """
    rows = []
    for s in samples:
        shown = s if history else s.without_history()
        prompt = messages(shown, mode)
        row = {**s.to_row(), "prompt": prompt}
        if not video:
            for m in prompt:
                if isinstance(m["content"], list):
                    m["content"] = [{"type": "image"} if p.get("type") == "video" else p for p in m["content"]]
            row["image"] = load_clip(s.frames[-1:], s.image_size, Path(root))[0]
        rows.append(row)
    return rows
