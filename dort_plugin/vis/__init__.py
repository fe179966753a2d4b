"""Pictures drawn with opencv: camera tiles with projected boxes, BEV plots of boxes and tracks,
legends, training curves, and the static ``report.html`` page."""
from .bev import draw_bev
from .camera_tiles import draw_boxes_on_image, draw_camera_tiles
from .sample_figure import draw_sample_figure
from .tracks_bev import draw_tracks_bev

__all__ = ["draw_bev", "draw_boxes_on_image", "draw_camera_tiles", "draw_sample_figure", "draw_tracks_bev"]
