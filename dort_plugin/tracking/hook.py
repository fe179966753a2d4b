"""``TrackerHook``: tracks the test predictions frame by frame during ``dort test --track``."""
from __future__ import annotations

import numpy as np
import torch

from dort_plugin.engine.hooks import Hook
from dort_plugin.evaluation.submission import default_meta, prediction_to_records, write_submission
from dort_plugin.registry import HOOKS, TASK_UTILS
from dort_plugin.structures.backend import to_numpy
from dort_plugin.tracking.tracker import Tracker
from dort_plugin.utils import dist


@HOOKS.register_module()
class TrackerHook(Hook):
    """Runs a :class:`Tracker` on each test prediction, in the loader's order.

    After each test iteration every prediction dict gains ``track_ids`` (K,) int64 aligned with
    its boxes: the id of the track a box belongs to, or -1 for a box the tracker does not use
    (below the score thresholds, suppressed by NMS, or of an untracked class), and
    ``track_scores`` (K,): the score of that box's track (the tracking submission's
    ``tracking_score``; 0 where the id is -1). With ``use_sigmas`` the tracker also reads the
    predictions' ``sigmas`` (the predicted uncertainty of the boxes, e.g. DORT's, see
    ``Tracker.centre_sigmas``) in place of its range-dependent noise model; off by default, since
    per-box sigmas did not beat the tuned range model even when they were the true noise
    (docs/results.md, the tracker section).
    The official tracking records (``tracking_id``, ``tracking_name``, ``tracking_score`` and the global box
    fields) of the tracked boxes are kept in :attr:`results` and written to ``out_file`` after the
    test epoch when one is given.

    The loader must present each scene's samples in time order on a single process (the test
    loaders do); the tracker raises an error naming the sample otherwise.

    Args:
        tracker: a ``Tracker`` config dict (``TASK_UTILS``) or instance; default settings if None.
        out_file: path of the nuScenes tracking result JSON, or None.
        use_sigmas: pass the predictions' ``sigmas`` to the tracker.
    """

    priority = 40  # before hooks that read the tracked predictions

    def __init__(self, tracker=None, out_file=None, use_sigmas: bool = False):
        if tracker is None:
            tracker = Tracker()
        elif isinstance(tracker, dict):
            tracker = TASK_UTILS.build({"type": "Tracker", **tracker})
        self.tracker = tracker
        self.out_file = out_file
        self.use_sigmas = bool(use_sigmas)
        self.results = {}

    def before_test(self, runner):
        if dist.get_world_size() > 1:
            raise RuntimeError("TrackerHook needs the test samples in order on one process; "
                               "run tracking without distributed inference")
        self.tracker.reset()
        self.results = {}

    def after_test_iter(self, runner, batch_idx, data_batch=None, outputs=None):
        for meta, pred in zip(data_batch["metas"], outputs):
            self.track(pred, meta)

    def track(self, pred: dict, meta: dict) -> dict:
        """Track one prediction dict in place (adds ``track_ids``) and keep its records.

        Args:
            pred: ``boxes (K, 9)``, ``scores (K,)``, ``labels (K,)`` (tensors or arrays).
            meta: ``sample_token``, ``scene_token``, ``timestamp``, ``ego2global``.

        Returns:
            the tracker's output for the frame (see :meth:`Tracker.update`).
        """
        ego2global = to_numpy(meta["ego2global"]).astype(np.float64)
        scores = to_numpy(pred["scores"])
        out = self.tracker.update(dict(
            sample_token=meta["sample_token"], scene_token=meta["scene_token"],
            timestamp=int(meta["timestamp"]), ego2global=ego2global,
            boxes=to_numpy(pred["boxes"]), scores=scores, labels=to_numpy(pred["labels"]),
            sigmas=to_numpy(pred["sigmas"]) if self.use_sigmas and pred.get("sigmas") is not None else None))
        ids = np.full(len(scores), -1, dtype=np.int64)
        ids[out["det_indices"]] = out["track_ids"]
        track_scores = np.zeros(len(scores), dtype=np.float64)  # as the tracking submission holds them
        track_scores[out["det_indices"]] = out["scores"]
        boxes = pred["boxes"]
        on_device = isinstance(boxes, torch.Tensor)
        pred["track_ids"] = torch.as_tensor(ids, device=boxes.device) if on_device else ids
        pred["track_scores"] = (torch.as_tensor(track_scores, device=boxes.device) if on_device
                                else track_scores)
        tracked = {k: out[k] for k in ("sample_token", "boxes", "scores", "labels", "track_ids")}
        self.results[meta["sample_token"]] = prediction_to_records(tracked, ego2global,
                                                                   tracking=True)
        return out

    def submission(self) -> dict:
        """The tracking results so far as a nuScenes tracking submission dict."""
        return {"meta": default_meta(), "results": dict(self.results)}

    def after_test_epoch(self, runner, metrics=None):
        if self.out_file is not None:
            write_submission(self.out_file, self.submission())
