"""One encoding per distinct clip: same outputs and gradients as encoding every copy, fewer rows through the tower."""

from __future__ import annotations

import copy

import pytest
import torch

from autodrive_p3.config import load_params
from autodrive_p3.policy.shared_clips import distinct_rows, share_repeated_clips
from autodrive_p3.policy.tiny import build_tiny

TEXTS = ["<answer_planning>[[0.1, 2.3], [0.2, 4.6]]</answer_planning>"] * 8


@pytest.fixture(scope="module")
def model():
    return build_tiny(TEXTS, load_params().model.tiny, seed=0)[0]


def _clips(model, n_distinct: int, grid=(2, 8, 12), seed: int = 0):
    """``n_distinct`` random clips in the tower's input layout: (patches, channels x temporal x patch x patch)."""
    v = model.config.vision_config
    width = v.in_channels * v.temporal_patch_size * v.patch_size**2
    g = torch.Generator().manual_seed(seed)
    t, h, w = grid
    return [torch.randn(t * h * w, width, generator=g) for _ in range(n_distinct)], torch.tensor([grid])


def _batch(clips, grid, order):
    return torch.cat([clips[i] for i in order]), grid.repeat(len(order), 1)


def test_distinct_rows_groups_equal_clips_and_keeps_first_copies():
    a, b = torch.ones(6, 4), torch.zeros(6, 4)
    pixels = torch.cat([a, b, a, a, b])
    firsts, owner = distinct_rows(pixels, torch.tensor([[1, 2, 3]] * 5))
    assert firsts == [0, 1] and owner == [0, 1, 0, 0, 1]


def test_distinct_rows_needs_equal_pixels_not_only_equal_fingerprints():
    a = torch.tensor([[1.0, 2.0], [3.0, 4.0]])
    b = torch.tensor([[4.0, 3.0], [2.0, 1.0]])  # same sum, other pixels
    assert distinct_rows(torch.cat([a, b]), torch.tensor([[1, 1, 2]] * 2)) == ([0, 1], [0, 1])


def test_distinct_rows_tells_grids_apart():
    x = torch.ones(4, 3)  # one pixel block read as a 1x2x2 clip and as a 1x1x4 clip
    assert distinct_rows(torch.cat([x, x]), torch.tensor([[1, 2, 2], [1, 1, 4]])) == ([0, 1], [0, 1])


def test_shared_encoding_equals_encoding_every_copy(model):
    plain = copy.deepcopy(model).model.visual
    shared = share_repeated_clips(copy.deepcopy(model)).model.visual
    clips, grid = _clips(model, 3)
    pixels, grids = _batch(clips, grid, [0, 0, 1, 2, 1, 0, 2, 2])  # a shuffled GRPO batch: groups interleaved
    with torch.no_grad():
        want, got = plain(pixels, grid_thw=grids), shared(pixels, grid_thw=grids)
    assert torch.allclose(got.pooler_output, want.pooler_output, atol=1e-6)
    assert torch.allclose(got.last_hidden_state, want.last_hidden_state, atol=1e-6)


def test_the_tower_sees_each_distinct_clip_once(model):
    m = copy.deepcopy(model)
    seen = []
    tower = m.model.visual
    encode = tower.forward
    tower.forward = lambda hidden_states, grid_thw, **kw: (
        seen.append(len(grid_thw)) or encode(hidden_states, grid_thw=grid_thw, **kw)
    )
    share_repeated_clips(m)
    clips, grid = _clips(model, 2)
    with torch.no_grad():
        m.model.visual(*_batch(clips, grid, [0] * 8 + [1] * 8))  # 2 prompts x group 8
        m.model.visual(*_batch(clips, grid, [0, 1]))  # nothing repeated (SFT, evaluation): one plain call
    assert seen == [2, 2]


def test_gradients_equal_encoding_every_copy(model):
    plain, shared = copy.deepcopy(model), share_repeated_clips(copy.deepcopy(model))
    clips, grid = _clips(model, 2, seed=1)
    pixels, grids = _batch(clips, grid, [0, 1, 1, 0, 0, 1])
    weights = torch.randn(len(pixels) // 4, model.config.vision_config.out_hidden_size, generator=torch.Generator())
    for m in (plain, shared):
        m.zero_grad()
        (m.model.visual(pixels, grid_thw=grids).pooler_output * weights).sum().backward()
    for (name, p), q in zip(plain.model.visual.named_parameters(), shared.model.visual.parameters(), strict=True):
        # float32 sums in another order: within 1e-5 of the largest entry (8.6e-6 of 6.5 seen)
        assert (p.grad - q.grad).abs().max() <= 1e-5 * p.grad.abs().max(), name


def test_wrapping_twice_wraps_once_and_finds_the_tower_under_a_wrapper(model):
    m = copy.deepcopy(model)

    class Wrapped(torch.nn.Module):  # DDP / DeepSpeed engines hold the model as .module
        def __init__(self, module):
            super().__init__()
            self.module = module

    share_repeated_clips(Wrapped(m))
    forward = m.model.visual.forward
    share_repeated_clips(m)
    assert m.model.visual.forward is forward and forward.__name__ == "forward"
    assert "share_repeated_clips" in forward.__qualname__
