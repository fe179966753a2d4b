"""DORT's recurrent refinement head, its RefineNet and the fusion of per-frame estimates (its loss
is ``models/losses/laplacian_loss.py``, its residual coder ``models/coders/box_residual_coder.py``)."""
from .fusion import FUSIONS, fuse_estimates, fusion_weights
from .recurrent_refine_head import RecurrentRefineHead
from .refine_net import DecoupledRefineNet, RefineNet, ResidualBlock

__all__ = ["FUSIONS", "fuse_estimates", "fusion_weights", "DecoupledRefineNet", "RecurrentRefineHead",
           "RefineNet", "ResidualBlock"]
