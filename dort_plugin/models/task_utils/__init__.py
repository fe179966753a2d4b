"""Model-side task utilities shared by heads: Gaussian heatmap targets, NMS, target assignment."""
from .circle_nms import circle_nms, greedy_suppress
from .gaussian import draw_gaussian, gaussian_radius
from .nearest_center_assigner import NearestCenterAssigner

__all__ = ["NearestCenterAssigner", "circle_nms", "draw_gaussian", "gaussian_radius", "greedy_suppress"]
