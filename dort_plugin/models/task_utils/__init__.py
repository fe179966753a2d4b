"""Model-side task utilities shared by heads: Gaussian heatmap targets, target assignment,
training-proposal jitter (NMS is ``dort_plugin.structures.nms``)."""
from .gaussian import draw_gaussian, gaussian_radius
from .nearest_center_assigner import NearestCenterAssigner
from .proposal_jitter import ProposalJitter

__all__ = ["NearestCenterAssigner", "ProposalJitter", "draw_gaussian", "gaussian_radius"]
