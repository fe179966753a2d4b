"""Tracking a detection result file offline (``dort track``), as ``TrackerHook`` tracks during a test.

The dataset's infos give the sample order (each scene's key frames in time order), the timestamps
and the ego poses; each sample's detections are moved into its reference frame and fed to the
same hook, so the two ways of tracking give the same tracks.
"""
from __future__ import annotations

import numpy as np

from dort_plugin.evaluation.submission import table_to_reference_boxes
from dort_plugin.tracking.hook import TrackerHook


def sample_order(infos) -> list:
    """Indices of ``infos`` scene by scene (first-appearance order), by timestamp within a scene."""
    first = {}
    for i, info in enumerate(infos):
        first.setdefault(info["scene_token"], i)
    return sorted(range(len(infos)),
                  key=lambda i: (first[infos[i]["scene_token"]], int(infos[i]["timestamp"])))


def track_results(infos, table, tracker_cfg=None) -> dict:
    """Track a detection :class:`BoxTable` (global frame) over ``infos``: a tracking submission."""
    hook = TrackerHook(tracker=tracker_cfg)
    hook.before_test(None)
    for i in sample_order(infos):
        info = infos[i]
        rows = np.flatnonzero(table.sample == i)
        ego2global = np.asarray(info["ego2global"], dtype=np.float64)
        pred = dict(boxes=table_to_reference_boxes(table, rows, ego2global),
                    scores=table.score[rows], labels=table.label[rows])
        meta = dict(sample_token=info["token"], scene_token=info["scene_token"],
                    timestamp=info["timestamp"], ego2global=ego2global)
        hook.track(pred, meta)
    return hook.submission()
