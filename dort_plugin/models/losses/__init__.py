"""Losses, registered in ``MODELS`` by class name (``loss_cls=dict(type='FocalLoss', ...)``).

Every loss is called as ``loss(pred, target, weight=None, avg_factor=None)`` and multiplies its
result by its ``loss_weight``; ``LaplacianLoss`` also takes the predicted log-scale:
``loss(pred, log_sigma, target, mask=None)``.
"""
from .cross_entropy_loss import CrossEntropyLoss
from .focal_loss import FocalLoss, GaussianFocalLoss
from .laplacian_loss import LaplacianLoss
from .regression_loss import L1Loss, SmoothL1Loss
from .utils import weight_reduce_loss

__all__ = ["CrossEntropyLoss", "FocalLoss", "GaussianFocalLoss", "L1Loss", "LaplacianLoss", "SmoothL1Loss",
           "weight_reduce_loss"]
