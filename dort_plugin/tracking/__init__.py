"""3D multi-object tracking: pre-processing, association, Kalman motion, life cycle, TrackerHook.

Importing the package registers ``Tracker``, ``DetectionPreprocessor`` and
``ConstantVelocityKalman`` in ``TASK_UTILS`` and ``TrackerHook`` in ``HOOKS``.
"""
from dort_plugin.tracking import association, class_params, hook, life_cycle, motion_model, preprocess, tracker
from dort_plugin.tracking.hook import TrackerHook
from dort_plugin.tracking.tracker import Tracker

__all__ = ["association", "class_params", "life_cycle", "motion_model", "preprocess", "hook",
           "tracker", "Tracker", "TrackerHook"]
