"""The contract every detector (proposal detector or DORT) follows.

A detector is an ``nn.Module`` registered in ``MODELS`` that takes the collated batch described
in ``docs/internals.md`` and offers:

* ``extract_feat(batch) -> dict``: image features and, for LSS-based detectors, the 2.5D frustum
  (``feats['frustum'] = dict(depth=(B, T, N, D, h, w) probabilities, context=(B, T, N, C, h, w))``)
  with the depth bins it used (``feats['depth_bins'] = (dmin, dmax, step)``) and feature stride
  (``feats['stride']``). DORT reuses these instead of recomputing them.
* optionally ``lift_frames(batch, frames) -> dict(depth, context)``: the frustum of more frames
  than the detector itself uses (``(B, len(frames), N, ...)``), for a DORT with a longer history.
* ``loss(batch, feats=None) -> dict[str, Tensor]``: every entry whose key contains ``'loss'`` is
  summed by the trainer; other entries are logged.
* ``predict_raw(batch, feats=None) -> list[dict]``: one dict per sample with ``boxes (N, 9)`` in
  the *feature frame* (the sample's reference frame with the BEV augmentation ``bda`` applied,
  the frame of ``gt_boxes`` and ``cam2ref``), ``scores (N,)`` and ``labels (N,)``. Subclasses
  implement this; a wrapper (DORT) calls it to refine boxes where the features are.
* ``predict(batch, feats=None) -> list[dict]``: the same with ``bda`` undone, i.e. in the
  sample's reference frame (see ``docs/conventions.md``). It is the one place where ``bda`` is
  undone (as mmdet3d's ``add_pred_to_datasample`` is its one post-processing point); subclasses
  do not override it.
* ``forward(batch, mode='loss' | 'predict')`` dispatching to ``loss`` and ``predict``.
"""
from __future__ import annotations

import torch
from torch import nn

from dort_plugin.structures.boxes import transform_boxes


def undo_bda(results: list, bda: torch.Tensor | None) -> list:
    """Predictions moved from the feature frame back to each sample's reference frame.

    Args:
        results: list over B of dicts with ``boxes (K, 9)`` (other keys are kept as they are).
        bda: ``(B, 4, 4)`` BEV augmentation of the batch, or None (nothing to undo).

    Returns:
        The same dicts, ``boxes`` replaced by ``inv(bda[b])`` applied to them.
    """
    if bda is None:
        return results
    for r, aug in zip(results, bda):
        r["boxes"] = transform_boxes(r["boxes"], torch.linalg.inv(aug.to(r["boxes"])))
    return results


class BaseDetector(nn.Module):
    """Base class: dispatches ``forward`` by mode; subclasses implement ``extract_feat``,
    ``loss`` and ``predict_raw``."""

    def extract_feat(self, batch: dict) -> dict:
        raise NotImplementedError

    def loss(self, batch: dict, feats: dict | None = None) -> dict:
        raise NotImplementedError

    def predict_raw(self, batch: dict, feats: dict | None = None) -> list:
        """Boxes in the feature frame (``bda`` applied), see the module docstring."""
        raise NotImplementedError(f"{type(self).__name__} must implement predict_raw(batch, feats=None): "
                                  "boxes in the frame of gt_boxes / cam2ref (bda applied); "
                                  "BaseDetector.predict undoes bda")

    def predict(self, batch: dict, feats: dict | None = None) -> list:
        """Boxes per sample in its reference frame (``bda`` undone): ``boxes (K, 9)``, ``scores``,
        ``labels`` (and whatever else :meth:`predict_raw` returns)."""
        return undo_bda(self.predict_raw(batch, feats), batch.get("bda"))

    def forward(self, batch: dict, mode: str = "loss"):
        if mode == "loss":
            return self.loss(batch)
        if mode == "predict":
            with torch.no_grad():
                return self.predict(batch)
        raise ValueError(f"forward(mode={mode!r}): mode must be 'loss' or 'predict'")
