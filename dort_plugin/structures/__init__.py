"""Geometry: the one place for boxes, transforms, IoU and camera projection."""
from dort_plugin.structures import backend, boxes, camera, iou, transforms
from dort_plugin.structures.boxes import (
    BOX_EDGES,
    CORNER_SIGNS,
    bev_corners,
    box_corners,
    check_boxes,
    limit_yaw,
    shift_boxes_in_time,
    transform_boxes,
)
from dort_plugin.structures.camera import augmented_intrinsics, project_boxes, project_points
from dort_plugin.structures.iou import bev_iou, bev_iou_aligned, convex_intersection_area, iou_3d, iou_3d_aligned

__all__ = [
    "backend", "boxes", "camera", "iou", "transforms",
    "BOX_EDGES", "CORNER_SIGNS", "bev_corners", "box_corners", "check_boxes", "limit_yaw",
    "shift_boxes_in_time", "transform_boxes",
    "augmented_intrinsics", "project_boxes", "project_points",
    "bev_iou", "bev_iou_aligned", "convex_intersection_area", "iou_3d", "iou_3d_aligned",
]
