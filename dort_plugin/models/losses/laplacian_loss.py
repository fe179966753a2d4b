"""The Laplacian (aleatoric-uncertainty) regression loss of DORT (paper Eq. 8).

Per attribute: ``sqrt(2) / σ * |Δ̂ - Δ| + log σ`` with ``σ = exp(s)``; the network predicts ``s``.
The refinement head sums it over the recurrent iterations with equal weights, RAFT-style.

``beta`` (β-NLL, Seitzer et al., ICLR 2022, here for the Laplace likelihood) multiplies each term
by ``σ^β`` without gradient. With β = 0 (the paper's loss) the residual's gradient is ``sqrt(2) / σ``:
the net learns quickly to call the hard examples uncertain and then learns their residuals slowly
(on the synthetic demo, 200 steps fitting a RefineNet to detector proposals cut their centre error
by 0.08 m with β = 0 and by 0.19 m with β = 1 or an L1 loss). With β = 1 the residual's gradient
is L1's and σ still converges to the same value, ``sqrt(2) |Δ̂ - Δ|`` in expectation.
"""
from __future__ import annotations

import math

import torch
from torch import nn

from dort_plugin.registry import MODELS


@MODELS.register_module()
class LaplacianLoss(nn.Module):
    """Mean over valid entries of the per-attribute Laplacian NLL, summed over attributes.

    Unlike the other losses it takes the predicted log-scale too:
    ``loss(pred, log_sigma, target, mask=None)``.

    Args:
        beta: β-NLL exponent (see the module docstring); 0 is the plain Laplacian NLL (Eq. 8).
        attribute_weights: optional (A,) weights of the attributes (for boxes: ``x, y, z, l, w,
            h, yaw, vx, vy``).
        loss_weight: multiplier of the result.
    """

    def __init__(self, beta: float = 0.0, attribute_weights=None, loss_weight: float = 1.0):
        super().__init__()
        self.beta = float(beta)
        self.attribute_weights = (None if attribute_weights is None
                                  else tuple(float(w) for w in attribute_weights))
        self.loss_weight = float(loss_weight)

    def forward(self, pred: torch.Tensor, log_sigma: torch.Tensor, target: torch.Tensor,
                mask: torch.Tensor | None = None) -> torch.Tensor:
        """Loss of ``pred`` against ``target``.

        Args:
            pred, log_sigma, target: (..., A).
            mask: (..., A) or broadcastable bool; entries to include (e.g. matched proposals,
                valid frames). Non-finite targets are always left out.

        Returns:
            Scalar: sum over attributes of the mean over included entries (0 if none), times
            ``loss_weight``.
        """
        finite = torch.isfinite(target)
        mask = finite if mask is None else (mask & finite)
        target = torch.where(finite, target, torch.zeros_like(target))
        nll = math.sqrt(2.0) * torch.exp(-log_sigma) * (pred - target).abs() + log_sigma
        if self.beta:
            nll = nll * torch.exp(self.beta * log_sigma).detach()
        nll = torch.where(mask, nll, torch.zeros_like(nll))
        count = mask.reshape(-1, mask.shape[-1]).sum(0).clamp(min=1).to(nll)
        per_attr = nll.reshape(-1, nll.shape[-1]).sum(0) / count
        if self.attribute_weights is not None:
            per_attr = per_attr * torch.as_tensor(self.attribute_weights, dtype=nll.dtype, device=nll.device)
        return self.loss_weight * per_attr.sum()
