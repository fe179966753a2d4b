"""Model-side task utilities shared by heads: Gaussian heatmap targets, target assignment (NMS is
``dort_plugin.structures.nms``)."""
from .gaussian import draw_gaussian, gaussian_radius
from .nearest_center_assigner import NearestCenterAssigner

__all__ = ["NearestCenterAssigner", "draw_gaussian", "gaussian_radius"]
