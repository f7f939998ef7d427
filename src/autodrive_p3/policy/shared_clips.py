"""Encode each distinct clip once per vision-tower call: a GRPO batch holds every prompt ``num_generations`` times.

A GRPO step sends the vision tower the same clip once per completion of its group: the rollout's prefill, the
reference and the policy log-prob forwards (and its backward) each encode 8 copies of every clip. Qwen2.5-VL's
tower attends within one video at a time (windows and frames of one ``grid_thw`` row), so a row's output does not
depend on the other rows of the call: :func:`share_repeated_clips` wraps the tower's ``forward`` to run the
distinct rows only and give every copy its row's output. Autograd sums the copies' gradients into the one encoding,
the same gradient as encoding each copy. A call with no repeated row (SFT, evaluation) goes through unchanged.

Measured by ``benchmarks/bench_train.py`` (docs/demo.md, "Training speed").
"""

from __future__ import annotations

from typing import Any

import torch
from transformers.modeling_outputs import BaseModelOutputWithPooling

MARK = "_p3_shared_clips"  # set on a wrapped tower: wrapping twice is a no-op


def distinct_rows(pixels: torch.Tensor, grid_thw: torch.Tensor) -> tuple[list[int], list[int]]:
    """``(firsts, owner)``: the index of each distinct row's first copy, and per row the position of its copy's
    entry in ``firsts``. A row is the ``prod(grid_thw[i])`` patches of video ``i``; rows are equal when their grids
    and every pixel value are (a cheap fingerprint first, then :func:`torch.equal`)."""
    sizes = grid_thw.prod(-1).tolist()
    rows = torch.split(pixels, sizes)
    firsts: list[int] = []
    owner: list[int] = []
    by_key: dict[tuple, list[int]] = {}  # fingerprint -> positions in ``firsts``
    with torch.no_grad():
        sums = torch.stack([r.sum() for r in rows]).tolist() if rows else []
    for i, row in enumerate(rows):
        key = (tuple(grid_thw[i].tolist()), sums[i])
        same = next((j for j in by_key.get(key, ()) if torch.equal(rows[firsts[j]], row)), None)
        if same is None:
            same = len(firsts)
            firsts.append(i)
            by_key.setdefault(key, []).append(same)
        owner.append(same)
    return firsts, owner


def share_repeated_clips(model: Any) -> Any:
    """Wrap the vision tower of a Qwen2.5-VL model (or a wrapper holding one) in place; returns ``model``."""
    tower = _tower(model)
    if tower is None or getattr(tower, MARK, False):
        return model
    encode = tower.forward  # the bound forward of the tower's class

    def forward(hidden_states: torch.Tensor, grid_thw: torch.Tensor, **kwargs: Any):
        if kwargs.get("output_attentions") or kwargs.get("output_hidden_states"):
            return encode(hidden_states, grid_thw=grid_thw, **kwargs)  # per-layer outputs stay the full batch's
        firsts, owner = distinct_rows(hidden_states, grid_thw)
        if len(firsts) == len(owner):
            return encode(hidden_states, grid_thw=grid_thw, **kwargs)
        sizes = grid_thw.prod(-1).tolist()
        rows = torch.split(hidden_states, sizes)
        grid = grid_thw[firsts]
        out = encode(torch.cat([rows[i] for i in firsts]), grid_thw=grid, **kwargs)
        merge = tower.spatial_merge_size**2
        patches = torch.split(out.last_hidden_state, grid.prod(-1).tolist())  # rows stay contiguous in both
        merged = torch.split(out.pooler_output, (grid.prod(-1) // merge).tolist())
        return BaseModelOutputWithPooling(
            last_hidden_state=torch.cat([patches[j] for j in owner]),
            pooler_output=torch.cat([merged[j] for j in owner]),
        )

    tower.forward = forward
    setattr(tower, MARK, True)
    return model


def _tower(model: Any) -> torch.nn.Module | None:
    """The vision tower under DDP / DeepSpeed wrappers (``.module``) and the HF model (``.model.visual``)."""
    m = getattr(model, "module", model)
    for path in (("model", "visual"), ("visual",)):
        node = m
        for name in path:
            node = getattr(node, name, None)
        if isinstance(node, torch.nn.Module):
            return node
    return None
