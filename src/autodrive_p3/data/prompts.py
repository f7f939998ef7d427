"""Sample -> chat messages: the paper's training / inference prompt and the processor inputs of its clip.

The prompt is the paper's (appendix "Prompts"), with the sample's command, ego state and history filled in, and
the clip as one video part: 6 frames for nuScenes (448x252, 3 s), 4 stitched frames for NAVSIM (672x168, 2 s),
both at 2 fps. Two variants (the paper's dual thinking): ``detailed`` asks for the chain of thought in the think
tags, ``fast`` asks for the same six tags with the think sections left empty. A third, ``adaptive`` (beyond the
paper), lets the model decide per scene: reason in the think tags, or leave them empty (docs/thinking-modes.md).

Processor inputs (:func:`video_kwargs`) pin what transformers would otherwise guess:

* ``video_metadata`` with ``fps=2``: without it the Qwen2.5-VL processor assumes 24 fps and M-RoPE's temporal
  positions (``second_per_grid_ts``) come out 12x too small; with it ``second_per_grid_ts == 1.0``.
* ``size`` with ``shortest_edge == longest_edge == W * H`` of the stored frame: the frames stay unresized (their
  sides are multiples of 28), so box coordinates stay in the stored frame's pixel space. Both stored sizes are
  112,896 px = 144 merged patches per 2-frame group: 432 visual tokens (nuScenes), 288 (NAVSIM).

The assistant turn (``with_answer``) is :func:`autodrive_p3.answer.target_text`, the one Sample -> answer
renderer; this module only asks for the format.

Example:
    >>> from autodrive_p3.types import Sample
    >>> s = Sample(sample_id="a", source="nuscenes", split="train", scene="s", frames=("f.jpg",) * 6,
    ...            image_size=(448, 252), speed=3.0, history=[(0, -1.5)] * 6, command="straight",
    ...            future=[(0, 1.5 * (t + 1)) for t in range(6)],
    ...            key_objects=[{"label": "car", "bbox_2d": (10, 20, 50, 60), "action": "stop"}])
    >>> visual_tokens(s)
    432
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from PIL import Image
from transformers.video_utils import VideoMetadata

from autodrive_p3.answer import PROMPT_MODES, TAGS, PromptMode, points_text, round_number, target_text
from autodrive_p3.types import Sample

FPS = 2.0  # frames are 0.5 s apart in both benchmarks
PATCH = 14
MERGE = 2
TEMPORAL_PATCH = 2


# The paper's prompt, sentence by sentence (appendix "Prompts"); "You current" is the paper's wording.
_INTRO = (
    "You are an expert driving assistant. As an expert driving assistant, analyze the {seconds}-second driving "
    "video context and answer the perception, prediction and planning question in the final frame."
)
_FORMAT = "Output format is '" + "\n".join(f"<{t}> </{t}>" for t in TAGS) + "'."
_THINK = {
    "detailed": "Output the step-by-step Chain-of-Thought (CoT) reasoning process in <think> </think> tags and "
    "final answer in <answer> </answer> tags, respectively.",
    # Fast mode (paper, "dual thinking"): same structure, answers only.
    "fast": "Leave the <think> </think> tags empty and output only the final answer in <answer> </answer> tags.",
    # Adaptive (beyond the paper): the model chooses; its first answer token is the choice (answer.thinks).
    "adaptive": "Decide whether this scene needs reasoning. If it does, output the step-by-step Chain-of-Thought "
    "(CoT) reasoning process in <think> </think> tags; if it does not, leave the <think> </think> tags empty. Output "
    "the final answer in <answer> </answer> tags.",
}
_STATE = {
    "nuscenes": "Ego Future Action is {command}. You current vehicle speed is {speed} m/s, and the historical "
    "trajectory of the ego vehicle is {history}.",
    "navsim": "Ego Future Action is {command}. You current ego status (vx, vy, ax, ay) is {status}, and the "
    "historical trajectory of the ego vehicle is {history}.",
}
COMMAND_TEXT = {"left": "turn left", "right": "turn right", "straight": "go straight", "stop": "stop"}


class PromptError(ValueError):
    """A sample cannot be turned into model input (missing frame, wrong size); the message names the file."""


def clip_seconds(sample: Sample) -> int:
    """The clip length the prompt names: 3 s for nuScenes (6 frames), 2 s for NAVSIM (4 frames), paper's wording."""
    return round(len(sample.frames) / FPS)


def prompt_text(sample: Sample, mode: PromptMode) -> str:
    """The user text of the prompt for ``sample`` in ``mode``."""
    if mode not in PROMPT_MODES:
        raise ValueError(f"mode must be one of {PROMPT_MODES}, got {mode!r}")
    state = _STATE[sample.source].format(
        command=COMMAND_TEXT[sample.command],
        speed=round_number(sample.speed),
        status=json.dumps([round_number(v) for v in sample.ego_status]),
        history=points_text(sample.history),
    )
    return "\n".join([_INTRO.format(seconds=clip_seconds(sample)), _FORMAT, _THINK[mode], state])


def messages(sample: Sample, mode: PromptMode, with_answer: bool = False) -> list[dict[str, Any]]:
    """Chat messages: one user turn (a video part, then the prompt); optionally the assistant target turn (fast or
    detailed: an adaptive target is one of the two, chosen by the caller)."""
    out: list[dict[str, Any]] = [
        {"role": "user", "content": [{"type": "video"}, {"type": "text", "text": prompt_text(sample, mode)}]}
    ]
    if with_answer:
        out.append({"role": "assistant", "content": [{"type": "text", "text": target_text(sample, mode)}]})
    return out


def frame_pixels(sample: Sample) -> int:
    """W x H of the stored frames; both sides must be multiples of 28 so the processor keeps them unresized."""
    w, h = sample.image_size
    if w % (PATCH * MERGE) or h % (PATCH * MERGE):
        raise PromptError(f"{sample.sample_id}: image_size {w}x{h} is not a multiple of 28 px on both sides")
    return w * h


def visual_tokens(sample: Sample) -> int:
    """Visual tokens of the clip: ceil(frames / 2) temporal groups x (W / 28) x (H / 28) merged patches."""
    frame_pixels(sample)
    w, h = sample.image_size
    groups = -(-len(sample.frames) // TEMPORAL_PATCH)
    return groups * (w // (PATCH * MERGE)) * (h // (PATCH * MERGE))


def load_frames(sample: Sample, root: str | Path = ".") -> list[Image.Image]:
    """The clip's frames (oldest first) as RGB images; each must be ``image_size``."""
    out = []
    for rel in sample.frames:
        path = Path(root) / rel
        try:
            with Image.open(path) as im:
                frame = im.convert("RGB")
        except FileNotFoundError:
            raise PromptError(f"{path}: frame of sample {sample.sample_id} not found") from None
        except OSError as e:
            raise PromptError(f"{path}: frame of sample {sample.sample_id} unreadable ({e})") from e
        if frame.size != tuple(sample.image_size):
            raise PromptError(f"{path}: frame is {frame.size}, sample {sample.sample_id} says {sample.image_size}")
        out.append(frame)
    return out


def clip_metadata(frames: list[Image.Image]) -> VideoMetadata:
    """2 fps metadata for a clip, every frame sampled (``second_per_grid_ts`` = 2 frames / 2 fps = 1 s)."""
    n = len(frames)
    w, h = frames[0].size
    return VideoMetadata(
        total_num_frames=n, fps=FPS, width=w, height=h, duration=n / FPS, frames_indices=list(range(n))
    )


def video_kwargs(clips: list[list[Image.Image]]) -> dict[str, Any]:
    """``videos_kwargs`` for a processor call on a batch: fps metadata and min = max pixels of the frames."""
    sizes = {f.size for clip in clips for f in clip}
    if len(sizes) != 1:
        raise PromptError(f"a batch mixes frame sizes {sorted(sizes)}; batch one benchmark at a time")
    w, h = sizes.pop()
    if w % (PATCH * MERGE) or h % (PATCH * MERGE):
        raise PromptError(f"frames of {w}x{h} px: both sides must be multiples of 28 to stay unresized")
    return {
        "video_metadata": [clip_metadata(c) for c in clips],
        "size": {"shortest_edge": w * h, "longest_edge": w * h},
        "do_sample_frames": False,
    }


def encode_clips(processor, conversations: list[list[dict]], clips: list[list[Image.Image]], generation: bool):
    """Processor outputs (``return_tensors="pt"``) for chat ``conversations``, each with one video ``clips[i]``.

    ``generation``: end with the assistant prompt and pad on the left (for ``generate``); else the conversations
    are complete and padded on the right (for training).
    """
    texts = [processor.apply_chat_template(c, tokenize=False, add_generation_prompt=generation) for c in conversations]
    processor.tokenizer.padding_side = "left" if generation else "right"
    return processor(text=texts, videos=clips, videos_kwargs=video_kwargs(clips), padding=True, return_tensors="pt")


def encode(processor, samples: list[Sample], mode: PromptMode, root: str | Path = ".", with_answer: bool = False):
    """:func:`encode_clips` for samples: their prompts (and answers, ``with_answer``) and their frames."""
    return encode_clips(
        processor,
        [messages(s, mode, with_answer) for s in samples],
        [load_frames(s, root) for s in samples],
        generation=not with_answer,
    )
