"""The module's weight average is the one diffusers' EMAModel computes, warm-up and cap included."""

import copy

import pytest
import torch
from diffusers.training_utils import EMAModel

from aermani.training.ema import WeightAverage, warmup_decay


def _moving_model(seed: int) -> torch.nn.Module:
    torch.manual_seed(seed)
    model = torch.nn.Sequential(torch.nn.Linear(5, 7), torch.nn.BatchNorm1d(7), torch.nn.Linear(7, 3))
    model(torch.randn(4, 5))  # running statistics move: buffers differ from their initial values
    return model


@pytest.mark.parametrize("decay", [0.9, 0.999])
def test_average_matches_diffusers_ema(decay):
    model = _moving_model(0)
    ours = WeightAverage(model, decay)
    ref = EMAModel(model.parameters(), decay=decay, foreach=False)
    gen = torch.Generator().manual_seed(1)
    for step in range(150):  # past the cap of 0.9 (reached at step 81)
        with torch.no_grad():
            for p in model.parameters():
                p.add_(torch.randn(p.shape, generator=gen) * 1e-2)
        ours.update(step)
        ref.step(model.parameters())
    # The first update differs by design (EMAModel copies the weights, the warm-up keeps 0.1 of them); later decays
    # scale that difference by about 1e-9 by step 50.
    for a, b in zip(ours.model.parameters(), ref.shadow_params):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-6)
    moved = sum((a - p).abs().max().item() for a, p in zip(ours.model.parameters(), model.parameters()))
    assert moved > 1e-3  # an average, not a copy of the live weights
    for a, b in zip(ours.model.buffers(), model.buffers()):
        assert torch.equal(a, b)


def test_warmup_decay_rule():
    assert warmup_decay(0, 0.999) == pytest.approx(0.1)
    assert warmup_decay(90, 0.999) == pytest.approx(91 / 100)
    assert warmup_decay(10_000, 0.999) == 0.999
    assert warmup_decay(5, 0.0) == 0.0


def test_average_is_a_frozen_eval_copy():
    model = _moving_model(2)
    avg = WeightAverage(model, 0.99)
    assert not avg.model.training and all(not p.requires_grad for p in avg.model.parameters())
    before = copy.deepcopy(avg.model.state_dict())
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(2.0)
    assert all(torch.equal(before[k], v) for k, v in avg.model.state_dict().items())  # not shared storage
