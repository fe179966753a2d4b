"""Losses of the PGD head against hand-computed values."""
import math

import pytest
import torch

import dort_plugin.models  # noqa: F401  (registers the losses)
from dort_plugin.registry import MODELS


def test_focal_loss_matches_formula(device):
    loss = MODELS.build(dict(type="FocalLoss", gamma=2.0, alpha=0.25, reduction="sum")).to(device)
    pred = torch.tensor([[0.0, 2.0], [-1.0, 0.5]], device=device)
    target = torch.tensor([1, 2], device=device)  # second row is background (C = 2)

    def term(x, positive):
        p = 1 / (1 + math.exp(-x))
        if positive:
            return -0.25 * (1 - p) ** 2 * math.log(p)
        return -0.75 * p ** 2 * math.log(1 - p)

    expected = term(0.0, False) + term(2.0, True) + term(-1.0, False) + term(0.5, False)
    assert loss(pred, target).item() == pytest.approx(expected, rel=1e-6)


def test_focal_loss_avg_factor_and_weight(device):
    loss = MODELS.build(dict(type="FocalLoss", loss_weight=2.0)).to(device)
    pred = torch.randn(5, 3).to(device)
    target = torch.tensor([0, 3, 1, 3, 2], device=device)
    total = MODELS.build(dict(type="FocalLoss", reduction="sum")).to(device)(pred, target)
    assert loss(pred, target, avg_factor=3).item() == pytest.approx(2.0 * total.item() / 3, rel=1e-5)
    weight = torch.tensor([1.0, 0.0, 0.0, 0.0, 0.0], device=device)
    single = MODELS.build(dict(type="FocalLoss", reduction="sum")).to(device)(pred[:1], target[:1])
    assert loss(pred, target, weight=weight, avg_factor=1).item() == pytest.approx(2 * single.item(), rel=1e-5)
    with pytest.raises(ValueError, match="targets"):
        loss(pred, torch.tensor([0, 4, 1, 3, 2], device=device))


def test_gaussian_focal_loss_matches_formula(device):
    loss = MODELS.build(dict(type="GaussianFocalLoss", reduction="sum")).to(device)
    pred = torch.tensor([0.8, 0.3], device=device)
    target = torch.tensor([1.0, 0.5], device=device)
    expected = -(0.2 ** 2) * math.log(0.8) - (0.5 ** 4) * (0.3 ** 2) * math.log(0.7)
    assert loss(pred, target).item() == pytest.approx(expected, rel=1e-5)


def test_smooth_l1_and_l1(device):
    pred = torch.tensor([0.0, 0.0, 0.0], device=device)
    target = torch.tensor([0.5, -2.0, 1.0], device=device)
    smooth = MODELS.build(dict(type="SmoothL1Loss", beta=1.0, reduction="none")).to(device)
    assert smooth(pred, target).tolist() == pytest.approx([0.125, 1.5, 0.5])
    l1 = MODELS.build(dict(type="L1Loss", loss_weight=0.5)).to(device)
    assert l1(pred, target).item() == pytest.approx(0.5 * 3.5 / 3)
    with pytest.raises(ValueError, match="shape"):
        l1(pred, target[:2])


def test_cross_entropy_softmax_and_sigmoid(device):
    ce = MODELS.build(dict(type="CrossEntropyLoss")).to(device)
    pred = torch.tensor([[1.0, 0.0]], device=device)
    assert ce(pred, torch.tensor([1], device=device)).item() == pytest.approx(math.log(1 + math.e), rel=1e-6)
    bce = MODELS.build(dict(type="CrossEntropyLoss", use_sigmoid=True, reduction="sum")).to(device)
    expected = -(0.3 * math.log(0.5) + 0.7 * math.log(0.5))
    assert bce(torch.tensor([0.0], device=device),
               torch.tensor([0.3], device=device)).item() == pytest.approx(expected, rel=1e-6)


def test_empty_positives_give_zero_not_nan(device):
    loss = MODELS.build(dict(type="SmoothL1Loss")).to(device)
    out = loss(torch.zeros(0, 3, device=device), torch.zeros(0, 3, device=device), avg_factor=0)
    assert out.item() == 0.0
