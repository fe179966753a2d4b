"""``DORT``: recurrent refinement of any registered proposal detector (paper Sec. 4).

Pipeline per batch:

1. The proposal detector runs (``extract_feat`` then ``predict``); its image features and, when
   it is LSS-based (BEVDepth-style), its 2.5D frustum are reused. A detector without a frustum
   (PGD-style) gets DORT's own ``view_transformer`` lifted from its image features.
2. The top-scoring proposals (at most ``max_proposals`` per sample) are refined ``num_iters``
   times by the ``refine_head`` on local volumes from the ``roi_extractor``; the rest pass through.
3. Training: proposals come from the detector, from noisy ground truth (``noisy_gt``, a
   ``NoisyGTProposals`` config, as augmentation), or both; each proposal is matched to the nearest
   ground truth of its class within ``match_distance`` metres (BEV); the matched ones are
   refined and the Laplacian sequence loss trains the head. With ``freeze_proposal_detector``
   (the paper's schedule: detector first) the detector is in eval mode without gradients;
   otherwise its own losses join.

The score of a refined box is its proposal's score.
"""
from __future__ import annotations

import contextlib

import torch

from dort_plugin.engine.checkpoint import load_checkpoint
from dort_plugin.models.base_detector import BaseDetector
from dort_plugin.registry import MODELS
from dort_plugin.structures.boxes import transform_boxes
from .detector_cache import DetectorOutputCache, checkpoint_fingerprint

PROPOSAL_SOURCES = ("detector", "noisy_gt", "both")


@MODELS.register_module()
class DORT(BaseDetector):
    """DORT wrapped around a proposal detector.

    Args:
        proposal_detector: config of any registered detector (``base_detector`` contract).
        roi_extractor: ``LocalVolumeRoIExtractor`` config (its ``motion`` picks pred/static/gt).
        refine_head: ``RecurrentRefineHead`` config; ``in_channels`` defaults to the frustum's
            context channels and ``spatial_size`` to the RoI extractor's (Y, X) cells.
        view_transformer: ``LSSViewTransformer`` config for detectors without a frustum; when
            given it is used even if the detector has one.
        num_iters: recurrent iterations k (paper: 3).
        share_backbone: reuse the detector's image features (True), as the paper does.
        freeze_proposal_detector: keep the detector frozen (eval mode, no gradients).
        proposal_source: training proposals, ``'detector' | 'noisy_gt' | 'both'``.
        noisy_gt: ``NoisyGTProposals`` config used when the source includes noisy GT.
        max_proposals: proposals refined per sample (highest scores first).
        match_distance: BEV distance (m) within which a proposal is matched to a GT of its class.
        depth_loss_weight: weight of DORT's own view transformer's depth loss.
        proposal_checkpoint: checkpoint of a trained proposal detector (its ``state_dict`` keys
            as saved by ``dort train`` of the detector's own config), loaded at construction.
        cache_detector_outputs: with a frozen detector whose frustum DORT reuses, keep each
            training sample's frustum and proposals in memory (CPU) after its first visit, so later
            epochs only run the refinement. Valid only with a deterministic training pipeline (no
            random image/BEV augmentation): the cache is keyed by sample token.
        cache_dir: with ``cache_detector_outputs``, also keep the cache on disk there (see
            ``detector_cache.py``), so later runs around the same detector checkpoint reuse it.
    """

    def __init__(self, proposal_detector: dict, roi_extractor: dict, refine_head: dict,
                 view_transformer: dict | None = None, num_iters: int = 3, share_backbone: bool = True,
                 freeze_proposal_detector: bool = True, proposal_source: str = "detector",
                 noisy_gt: dict | None = None, max_proposals: int = 100, match_distance: float = 2.0,
                 depth_loss_weight: float = 1.0, proposal_checkpoint: str | None = None,
                 cache_detector_outputs: bool = False, cache_dir: str | None = None):
        super().__init__()
        if proposal_source not in PROPOSAL_SOURCES:
            raise ValueError(f"DORT: proposal_source must be one of {PROPOSAL_SOURCES}, got {proposal_source!r}")
        if proposal_source != "detector" and noisy_gt is None:
            raise ValueError(f"DORT: proposal_source={proposal_source!r} needs a noisy_gt config")
        if not share_backbone:
            raise NotImplementedError("DORT: share_backbone=False (a second image trunk) is not supported yet")
        self.proposal_detector = MODELS.build(proposal_detector)
        self.view_transformer = MODELS.build(view_transformer) if view_transformer else None
        self.roi_extractor = MODELS.build(roi_extractor)
        refine_head = dict(refine_head)
        if "in_channels" not in refine_head:
            if self.view_transformer is not None:
                refine_head["in_channels"] = self.view_transformer.context_channels
            else:
                refine_head["in_channels"] = self.proposal_detector.view_transformer.context_channels
        refine_head.setdefault("spatial_size", self.roi_extractor.grid_shape[1:])
        self.refine_head = MODELS.build(refine_head)
        self.noisy_gt = MODELS.build(noisy_gt) if noisy_gt else None
        self.num_iters = num_iters
        self.freeze_proposal_detector = freeze_proposal_detector
        self.proposal_source = proposal_source
        self.max_proposals = max_proposals
        self.match_distance = match_distance
        self.depth_loss_weight = depth_loss_weight
        if proposal_checkpoint:
            state = load_checkpoint(proposal_checkpoint)
            self.proposal_detector.load_state_dict(state.get("state_dict", state))
        if freeze_proposal_detector:
            self.proposal_detector.requires_grad_(False)
        if cache_detector_outputs and not (freeze_proposal_detector and self.view_transformer is None):
            raise ValueError("DORT: cache_detector_outputs needs freeze_proposal_detector=True and the "
                             "detector's own frustum (no view_transformer)")
        if cache_dir and not (cache_detector_outputs and proposal_checkpoint):
            raise ValueError("DORT: cache_dir needs cache_detector_outputs=True and a proposal_checkpoint "
                             "(the cache on disk belongs to one detector's weights)")
        self._cache = None
        if cache_detector_outputs:
            self._cache = DetectorOutputCache(cache_dir, checkpoint_fingerprint(proposal_checkpoint) if cache_dir else None)

    def set_epoch(self, epoch: int) -> None:
        """Forwards the training epoch to the noisy-GT augmentation (new noise each epoch)."""
        if self.noisy_gt is not None:
            self.noisy_gt.set_epoch(epoch)

    def train(self, mode: bool = True):
        super().train(mode)
        if self.freeze_proposal_detector:
            self.proposal_detector.eval()  # frozen BatchNorm statistics too
        return self

    # ------------------------------------------------------------------ features
    def _detector_context(self):
        return torch.no_grad() if self.freeze_proposal_detector else contextlib.nullcontext()

    def extract_feat(self, batch: dict) -> dict:
        """The detector's features plus the frustum DORT samples (``feats['dort_frustum']``)."""
        if self._cache is not None and self.training:
            return self._cached_feat(batch)
        return self._compute_feat(batch)

    def _compute_feat(self, batch: dict) -> dict:
        with self._detector_context():
            feats = self.proposal_detector.extract_feat(batch)
        if self.view_transformer is not None:
            vt = self.view_transformer
            img_feats = feats["img_feats"]
            frustum = vt.lift(img_feats, batch["intrinsics"], batch["ida"], batch["cam2ref"],
                              batch["bda"][:, None, None])
            feats["dort_frustum"] = dict(frustum=frustum, depth_bins=vt.dbound, stride=vt.stride, own=True)
        else:
            if "frustum" not in feats:
                raise ValueError(f"DORT: {type(self.proposal_detector).__name__} has no frustum; "
                                 "give DORT a view_transformer config (e.g. LSSViewTransformer)")
            feats["dort_frustum"] = dict(frustum=feats["frustum"], depth_bins=feats["depth_bins"],
                                         stride=feats["stride"], own=False)
        return feats

    def _cached_feat(self, batch: dict) -> dict:
        """Frustum and proposals of a frozen detector, from the per-sample cache when present."""
        tokens = [m["sample_token"] for m in batch["metas"]]
        if not all(t in self._cache for t in tokens):
            if "img" not in batch:
                missing = [t for t in tokens if t not in self._cache]
                raise ValueError(f"DORT: samples {missing} are not in the detector cache and the batch has no "
                                 "images to compute them (fill the cache first, or load the images)")
            feats = self._compute_feat(batch)
            props = self._raw_proposals(batch, feats, training=False)
            fr = feats["dort_frustum"]
            for b, t in enumerate(tokens):
                self._cache.put(t, dict(depth=fr["frustum"]["depth"][b].cpu(), context=fr["frustum"]["context"][b].cpu(),
                                        proposals={k: v.cpu() for k, v in props[b].items()},
                                        depth_bins=tuple(fr["depth_bins"]), stride=fr["stride"]))
        device = batch["intrinsics"].device  # the images may not be loaded at all
        entries = [self._cache.get(t) for t in tokens]
        frustum = {k: torch.stack([e[k] for e in entries]).to(device) for k in ("depth", "context")}
        return dict(dort_frustum=dict(frustum=frustum, depth_bins=entries[0]["depth_bins"],
                                      stride=entries[0]["stride"], own=False),
                    cached_proposals=[{k: v.to(device) for k, v in e["proposals"].items()} for e in entries])

    # ------------------------------------------------------------------ proposals
    def _proposals(self, batch: dict, feats: dict, training: bool) -> list:
        """Proposals per sample in the ``bda`` frame of the frustum, GT and ``cam2ref``
        (detectors return boxes with ``bda`` undone; refinement happens where the features are)."""
        props = self._raw_proposals(batch, feats, training)
        for p, bda in zip(props, batch["bda"]):
            p["boxes"] = transform_boxes(p["boxes"], bda.to(p["boxes"]))
        return props

    def _raw_proposals(self, batch: dict, feats: dict, training: bool) -> list:
        props = []
        if "cached_proposals" in feats and self.proposal_source in ("detector", "both"):
            props = [dict(p) for p in feats["cached_proposals"]]
        elif not training or self.proposal_source in ("detector", "both"):
            with torch.no_grad():
                props = [dict(p) for p in self.proposal_detector.predict(batch, feats)]
        if training and self.proposal_source in ("noisy_gt", "both"):
            with torch.no_grad():
                noisy = self.noisy_gt.predict(batch)
            props = noisy if not props else [
                {k: torch.cat([a[k], b[k].to(a[k])]) for k in ("boxes", "scores", "labels")}
                for a, b in zip(props, noisy)]
        return props

    def _select(self, proposals: list):
        """Top ``max_proposals`` of each sample: flat (R, 9) boxes, (R,) labels, batch index, and
        the split (each sample's chosen indices)."""
        boxes, labels, batch_idx, chosen = [], [], [], []
        for b, p in enumerate(proposals):
            order = p["scores"].argsort(descending=True)[: self.max_proposals]
            chosen.append(order)
            boxes.append(p["boxes"][order].float())
            labels.append(p["labels"][order])
            batch_idx.append(torch.full((len(order),), b, dtype=torch.long, device=p["boxes"].device))
        return torch.cat(boxes), torch.cat(labels), torch.cat(batch_idx), chosen

    def _match(self, boxes, labels, batch_idx, batch):
        """Nearest same-class GT within ``match_distance`` in BEV: targets (R, 9), matched (R,)."""
        targets = boxes.new_zeros(boxes.shape)
        matched = torch.zeros(len(boxes), dtype=torch.bool, device=boxes.device)
        for b, (gt, gt_labels) in enumerate(zip(batch["gt_boxes"], batch["gt_labels"])):
            rows = (batch_idx == b).nonzero(as_tuple=True)[0]
            if len(rows) == 0 or len(gt) == 0:
                continue
            dist = torch.cdist(boxes[rows, :2], gt[:, :2].to(boxes))
            dist = dist.masked_fill(labels[rows, None] != gt_labels[None].to(labels), float("inf"))
            best, idx = dist.min(dim=1)
            ok = best < self.match_distance
            targets[rows[ok]] = gt[idx[ok]].to(boxes)
            matched[rows[ok]] = True
        return targets, matched

    # ------------------------------------------------------------------ refinement
    def _refine(self, boxes, batch_idx, feats, batch, gt_velocity=None):
        fr = feats["dort_frustum"]
        extract = lambda b: self.roi_extractor(b, batch_idx, fr["frustum"], batch, fr["depth_bins"],  # noqa: E731
                                               fr["stride"], gt_velocity=gt_velocity)[0]
        time_offsets = batch["time_offsets"].to(boxes)[batch_idx]
        frame_valid = batch["frame_valid"].to(boxes.device)[batch_idx]
        return self.refine_head(boxes, extract, time_offsets, frame_valid, self.num_iters)

    def loss(self, batch: dict, feats: dict | None = None) -> dict:
        feats = feats or self.extract_feat(batch)
        proposals = self._proposals(batch, feats, training=True)
        boxes, labels, batch_idx, _ = self._select(proposals)
        targets, matched = self._match(boxes, labels, batch_idx, batch)
        num_matched = matched.float().sum()
        if bool(matched.any()):
            # Only matched proposals have targets: refining the others would cost as much and
            # teach nothing (they are about three quarters of the demo detector's top 50).
            boxes, batch_idx, targets = boxes[matched], batch_idx[matched], targets[matched]
            matched = matched[matched]
        gt_velocity = targets[:, 7:9] if self.roi_extractor.motion == "gt" else None
        _, iterations = self._refine(boxes, batch_idx, feats, batch, gt_velocity)
        losses = self.refine_head.loss(iterations, targets, matched)
        losses["num_matched"] = num_matched
        fr = feats["dort_frustum"]
        if fr["own"] and "depth_gt" in batch and self.depth_loss_weight:
            losses["loss_dort_depth"] = self.depth_loss_weight * self.view_transformer.loss(
                fr["frustum"]["depth"][:, 0], batch["depth_gt"][:, 0])
        if not self.freeze_proposal_detector:
            # Joint training: the detector's own losses join (the trainer sums keys with 'loss').
            losses.update({f"det.{k}": v for k, v in self.proposal_detector.loss(batch, feats).items()})
        return losses

    def predict(self, batch: dict, feats: dict | None = None) -> list:
        feats = feats or self.extract_feat(batch)
        proposals = self._proposals(batch, feats, training=False)
        boxes, labels, batch_idx, chosen = self._select(proposals)
        gt_velocity = None
        if self.roi_extractor.motion == "gt":
            targets, matched = self._match(boxes, labels, batch_idx, batch)
            gt_velocity = torch.where(matched[:, None], targets[:, 7:9], boxes[:, 7:9])
        refined, _ = self._refine(boxes, batch_idx, feats, batch, gt_velocity)
        out = []
        for b, (p, order) in enumerate(zip(proposals, chosen)):
            result = {k: v.clone() for k, v in p.items() if k in ("boxes", "scores", "labels")}
            result["boxes"][order] = refined[batch_idx == b].to(result["boxes"])
            result["boxes"] = transform_boxes(result["boxes"], torch.linalg.inv(batch["bda"][b].to(result["boxes"])))
            out.append(result)
        return out
