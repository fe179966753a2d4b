"""``NuScenesMetric``: nuScenes detection (and tracking) metrics of in-memory predictions.

Predictions are the prediction dicts of ``docs/internals.md`` (reference frame, with
``sample_token`` and, for tracking, ``track_ids``); the ground truth comes from the dataset's info
dicts. Both go through the submission conversion, the devkit's filters, then the metrics, so the
numbers are those the devkit gives for the same submission (see ``gt.py`` for bike racks).
"""
from __future__ import annotations

import time

from dort_plugin.datasets.classes import CLASSES
from dort_plugin.evaluation.detection import DETECTION_CONFIG, TP_METRIC_NAMES, evaluate_detection
from dort_plugin.evaluation.gt import SampleIndex, gt_table
from dort_plugin.evaluation.submission import (
    default_meta,
    predictions_to_submission,
    predictions_to_table,
    write_submission,
)
from dort_plugin.evaluation.table import BoxTable, filter_boxes
from dort_plugin.evaluation.tracking import TRACKING_CONFIG, evaluate_tracking
from dort_plugin.registry import METRICS


def evaluate_detection_table(pred: BoxTable, infos, meta: dict | None = None,
                             bike_racks: dict | None = None) -> dict:
    """Detection metrics in the devkit's ``metrics_summary.json`` schema.

    Args:
        pred: unfiltered predictions over the infos' tokens.
        infos: info dicts of the evaluated samples.
        meta: the submission's ``meta`` (copied into the summary, as the devkit does).
        bike_racks: optional racks (:func:`~dort_plugin.evaluation.gt.bike_racks_from_tables`).
    """
    start = time.time()
    index = SampleIndex(infos)
    cfg = DETECTION_CONFIG
    gt = filter_boxes(gt_table(infos), index.ego_translation, cfg["class_range"], CLASSES, bike_racks)
    pred = filter_boxes(pred, index.ego_translation, cfg["class_range"], CLASSES, bike_racks)
    summary = evaluate_detection(gt, pred, cfg)
    return {**summary, "eval_time": time.time() - start, "cfg": cfg, "meta": dict(meta or {})}


def evaluate_tracking_table(pred: BoxTable, infos, meta: dict | None = None,
                            interpolation: str = "devkit", bike_racks: dict | None = None) -> dict:
    """Tracking metrics in the devkit's tracking ``metrics_summary.json`` schema (args as above)."""
    start = time.time()
    index = SampleIndex(infos)
    cfg = TRACKING_CONFIG
    gt = filter_boxes(gt_table(infos), index.ego_translation, cfg["class_range"], CLASSES, bike_racks)
    pred = filter_boxes(pred, index.ego_translation, cfg["class_range"], CLASSES, bike_racks)
    summary = evaluate_tracking(gt, pred, index.scene, index.time, cfg, interpolation)
    return {**summary, "eval_time": time.time() - start, "cfg": cfg, "meta": dict(meta or {})}


def flat_detection(summary: dict) -> dict:
    """Scalars of a detection summary: ``NDS``, ``mAP``, ``mATE``..., ``AP/<class>``."""
    out = {"NDS": summary["nd_score"], "mAP": summary["mean_ap"]}
    out.update({TP_METRIC_NAMES[m]: v for m, v in summary["tp_errors"].items()})
    out.update({f"AP/{c}": v for c, v in summary["mean_dist_aps"].items()})
    return out


def flat_tracking(summary: dict) -> dict:
    """Scalars of a tracking summary: ``AMOTA``, ``AMOTP``, ``MOTA``, ``IDS``..., ``AMOTA/<class>``."""
    out = {name.upper(): summary[name] for name in summary if name not in ("label_metrics", "cfg", "meta", "eval_time")}
    out.update({f"AMOTA/{c}": v for c, v in summary["label_metrics"]["amota"].items()})
    return out


@METRICS.register_module()
class NuScenesMetric:
    """nuScenes metrics of a runner's predictions (``val_evaluator = dict(type='NuScenesMetric')``).

    Args:
        tracking: also compute the tracking metrics (predictions need ``track_ids``).
        attribute: attribute mode of the submission (``"default"`` or ``"speed"``).
        interpolation: tracking's track interpolation, ``"devkit"`` (issue #1141) or ``"linear"``.
        result_file: also write the detection submission JSON there (and the tracking one next
            to it with a ``_tracking`` suffix).
    """

    def __init__(self, tracking: bool = False, attribute: str = "default",
                 interpolation: str = "devkit", result_file: str | None = None):
        self.tracking = tracking
        self.attribute = attribute
        self.interpolation = interpolation
        self.result_file = result_file
        self.summaries = {}

    def evaluate(self, predictions, dataset) -> dict:
        """Metrics of ``predictions`` against a dataset (with ``infos``) or a list of infos.

        Returns:
            Flat scalars (:func:`flat_detection`, and :func:`flat_tracking` prefixed
            ``tracking/``); the full devkit-schema summaries stay in ``self.summaries``.
        """
        infos = list(getattr(dataset, "infos", dataset))
        meta = default_meta()
        self._write(predictions, infos, False, "")
        self.summaries["detection"] = evaluate_detection_table(
            predictions_to_table(predictions, infos, attribute=self.attribute), infos, meta)
        out = flat_detection(self.summaries["detection"])
        if self.tracking:
            self._write(predictions, infos, True, "_tracking")
            self.summaries["tracking"] = evaluate_tracking_table(
                predictions_to_table(predictions, infos, tracking=True), infos, meta, self.interpolation)
            out.update({f"tracking/{k}": v for k, v in flat_tracking(self.summaries["tracking"]).items()})
        return out

    def _write(self, predictions, infos, tracking, suffix):
        if self.result_file:
            path = str(self.result_file)
            stem = path[:-5] if path.endswith(".json") else path
            sub = predictions_to_submission(predictions, infos, tracking, self.attribute)
            write_submission(f"{stem}{suffix}.json", sub)
