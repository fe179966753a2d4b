"""``DORT``: recurrent refinement of any registered proposal detector (paper Sec. 4).

Pipeline per batch:

1. The proposal detector runs (``extract_feat`` then ``predict_raw``: boxes in the feature frame,
   ``bda`` applied, where the frustum, ``cam2ref`` and the ground truth are); its image features
   and, when it is LSS-based (BEVDepth-style), its 2.5D frustum are reused. A detector without a
   frustum (PGD-style) gets DORT's own ``view_transformer`` lifted from its image features.
2. The top-scoring proposals (at most ``max_proposals`` per sample) are refined ``num_iters``
   times by the ``refine_head`` on local volumes from the ``roi_extractor``; the rest pass through.
3. Training: proposals come from the detector, from noisy ground truth (``noisy_gt``, a
   ``NoisyGTProposals`` config, as augmentation), or both; the ``assigner`` (``TASK_UTILS``,
   default ``NearestCenterAssigner``: the nearest ground truth of the proposal's class within 2 m in
   BEV) gives each proposal its target; the matched ones are refined and the head's
   ``loss_refine`` (the Laplacian loss, summed over iterations) trains it; an optional
   ``proposal_jitter`` (``ProposalJitter``) moves the matched proposals by new noise every step,
   so a long schedule over cached detector outputs does not memorise their residuals. With
   ``freeze_proposal_detector`` (the paper's schedule: detector first) the detector is in eval
   mode without gradients; otherwise its own losses join.

The score of a refined box is its proposal's score. ``bda`` is undone once, by
:meth:`BaseDetector.predict` on the output of :meth:`DORT.predict_raw`.

The steps are public for analyses and benchmarks: :meth:`DORT.compute_feat`,
:meth:`DORT.get_proposals`, :meth:`DORT.select_proposals`, :meth:`DORT.assign_targets` and
:meth:`DORT.refine`.
"""
from __future__ import annotations

import contextlib

import torch

from dort_plugin.models.base_detector import BaseDetector
from dort_plugin.models.roi_extractors.local_volume import MOTIONS
from dort_plugin.registry import MODELS, TASK_UTILS
from dort_plugin.utils.checkpoint_io import load_checkpoint

from .detector_cache import DetectorOutputCache, checkpoint_fingerprint

PROPOSAL_SOURCES = ("detector", "noisy_gt", "both")


@MODELS.register_module()
class DORT(BaseDetector):
    """DORT wrapped around a proposal detector.

    Args:
        proposal_detector: config of any registered detector (``base_detector`` contract).
        roi_extractor: ``LocalVolumeRoIExtractor`` config (its ``motion`` picks pred/static/gt).
        refine_head: ``RecurrentRefineHead`` config; ``in_channels`` defaults to the channels of
            the RoI extractor's volumes (the frustum's context channels, twice with its
            ``with_static``) and ``spatial_size`` to the RoI extractor's (Y, X) cells.
        view_transformer: ``LSSViewTransformer`` config for detectors without a frustum; when
            given it is used even if the detector has one.
        num_iters: recurrent iterations k (paper: 3).
        num_frames: frames the refinement uses, the current one first (None: every frame of the
            detector's frustum). 1 is the single-frame control: the current frame's local volume alone, no
            temporal cost volume (the detector still sees all its frames). More frames than the
            detector's own: it lifts the others too (``lift_frames``; the dataset must load them).
        share_backbone: reuse the detector's image features (True), as the paper does.
        freeze_proposal_detector: keep the detector frozen (eval mode, no gradients).
        proposal_source: training proposals, ``'detector' | 'noisy_gt' | 'both'``.
        noisy_gt: ``NoisyGTProposals`` config used when the source includes noisy GT.
        max_proposals: proposals refined per sample (highest scores first).
        assigner: ``TASK_UTILS`` config of the proposal-to-target assignment (an object with
            ``assign(boxes, labels, batch_idx, gt_boxes, gt_labels) -> (targets, matched)``);
            default ``NearestCenterAssigner(max_distance=2.0)``.
        proposal_jitter: ``TASK_UTILS`` config of a training-time jitter of the matched
            proposals (``ProposalJitter``), applied after the assignment; None: no jitter.
        depth_loss_weight: weight of DORT's own view transformer's depth loss.
        proposal_checkpoint: checkpoint of a trained proposal detector (its ``state_dict`` keys
            as saved by ``dort train`` of the detector's own config), loaded at construction.
        cache_detector_outputs: with a frozen detector whose frustum DORT reuses, keep each
            training sample's frustum and proposals in memory (CPU) after its first visit, so later
            epochs only run the refinement. Valid only with a deterministic training pipeline (no
            random image/BEV augmentation): the cache is keyed by sample token.
        cache_dir: with ``cache_detector_outputs``, also keep the cache on disk there (see
            ``detector_cache.py``), so later runs around the same detector checkpoint reuse it.
        coarse_grid: None (the paper) or options of ``roi_extractor`` (e.g.
            ``dict(xy_range=(-10.0, 10.0), cell_size=1.6)``) that make the coarse RoI extractor of the
            head's first ``refine_head.coarse_iters`` iterations (its motion and axes are the
            extractor's); both must be given together.
        train_motion: None (the paper: training warps the past frames as evaluation does) or
            the object motion of the training warp alone (``'pred' | 'static' | 'gt'``). ``'gt'``
            with ``roi_extractor.motion='pred'`` is teacher forcing: the matched training proposals'
            past frames are warped by their true velocity, so the net learns from aligned volumes,
            and evaluation warps by the velocity it predicts.
        train_gt_motion_prob: scheduled sampling of the training warp (not in the paper): each
            matched proposal of a step is warped by its target's velocity with this probability, in
            every iteration, and by the training warp's motion otherwise (with ``'pred'``: its own
            velocity); the targets stay the same. 0 (default) draws no random numbers; 1 is
            ``train_motion='gt'``. Evaluation does not use it.
    """

    def __init__(self, proposal_detector: dict, roi_extractor: dict, refine_head: dict,
                 view_transformer: dict | None = None, num_iters: int = 3, num_frames: int | None = None,
                 share_backbone: bool = True,
                 freeze_proposal_detector: bool = True, proposal_source: str = "detector",
                 noisy_gt: dict | None = None, max_proposals: int = 100,
                 assigner: dict = dict(type="NearestCenterAssigner", max_distance=2.0),
                 proposal_jitter: dict | None = None,
                 depth_loss_weight: float = 1.0, proposal_checkpoint: str | None = None,
                 cache_detector_outputs: bool = False, cache_dir: str | None = None,
                 coarse_grid: dict | None = None, train_motion: str | None = None,
                 train_gt_motion_prob: float = 0.0):
        super().__init__()
        if train_motion is not None and train_motion not in MOTIONS:
            raise ValueError(f"DORT: train_motion must be None or one of {MOTIONS}, got {train_motion!r}")
        self.train_motion = train_motion
        if not 0.0 <= float(train_gt_motion_prob) <= 1.0:
            raise ValueError(f"DORT: train_gt_motion_prob must be in [0, 1], got {train_gt_motion_prob!r}")
        self.train_gt_motion_prob = float(train_gt_motion_prob)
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
            lifting = self.view_transformer if self.view_transformer is not None else \
                self.proposal_detector.view_transformer
            # The extractor may stack more than one volume per frame (with_static).
            refine_head["in_channels"] = self.roi_extractor.out_channels(lifting.context_channels)
        refine_head.setdefault("spatial_size", self.roi_extractor.grid_shape[1:])
        if (coarse_grid is None) != (not refine_head.get("coarse_iters", 0)):
            raise ValueError("DORT: coarse_grid and refine_head.coarse_iters > 0 go together (got coarse_grid="
                             f"{coarse_grid!r}, coarse_iters={refine_head.get('coarse_iters', 0)!r})")
        self.coarse_roi_extractor = None
        if coarse_grid is not None:
            self.coarse_roi_extractor = MODELS.build(dict(roi_extractor, **coarse_grid))
            refine_head.setdefault("coarse_spatial_size", self.coarse_roi_extractor.grid_shape[1:])
        self.refine_head = MODELS.build(refine_head)
        self.noisy_gt = MODELS.build(noisy_gt) if noisy_gt else None
        self.num_iters = num_iters
        if num_frames is not None and int(num_frames) < 1:
            raise ValueError(f"DORT: num_frames must be >= 1 or None, got {num_frames}")
        self.num_frames = None if num_frames is None else int(num_frames)
        self.freeze_proposal_detector = freeze_proposal_detector
        self.proposal_source = proposal_source
        self.max_proposals = max_proposals
        self.assigner = TASK_UTILS.build(assigner)
        self.proposal_jitter = TASK_UTILS.build(proposal_jitter) if proposal_jitter else None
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
            fingerprint = checkpoint_fingerprint(proposal_checkpoint) if cache_dir else None
            self._cache = DetectorOutputCache(cache_dir, fingerprint)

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
        return self.compute_feat(batch)

    def compute_feat(self, batch: dict) -> dict:
        """The detector's features and ``dort_frustum`` (the frustum DORT samples, with its
        ``depth_bins``, ``stride`` and ``own``: whether DORT lifted it itself), never cached."""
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
            feats["dort_frustum"] = dict(frustum=self._longer_history(feats["frustum"], batch),
                                         depth_bins=feats["depth_bins"], stride=feats["stride"], own=False)
        return feats

    def _longer_history(self, frustum: dict, batch: dict) -> dict:
        """The detector's frustum, extended by the frames DORT uses beyond those the detector's BEV
        encoder takes (``num_frames`` above the detector's: e.g. 2 past keyframes around a 2-frame
        BEVDepth). The detector lifts them as it lifts its own past frames, without gradients."""
        have = frustum["depth"].shape[1]
        if self.num_frames is None or self.num_frames <= have:
            return frustum
        lift = getattr(self.proposal_detector, "lift_frames", None)
        if lift is None:
            raise ValueError(f"DORT: num_frames={self.num_frames} but {type(self.proposal_detector).__name__} "
                             f"lifts {have} frame(s) and has no lift_frames() for more")
        with torch.no_grad():
            extra = lift(batch, range(have, self.num_frames))
        return {k: torch.cat([frustum[k], extra[k]], dim=1) for k in ("depth", "context")}

    def _cached_feat(self, batch: dict) -> dict:
        """Frustum and proposals of a frozen detector, from the per-sample cache when present."""
        tokens = [m["sample_token"] for m in batch["metas"]]
        if not all(t in self._cache for t in tokens):
            if "img" not in batch:
                missing = [t for t in tokens if t not in self._cache]
                raise ValueError(f"DORT: samples {missing} are not in the detector cache and the batch has no "
                                 "images to compute them (fill the cache first, or load the images)")
            feats = self.compute_feat(batch)
            props = self.get_proposals(batch, feats, training=False)
            fr = feats["dort_frustum"]
            for b, t in enumerate(tokens):
                self._cache.put(t, dict(depth=fr["frustum"]["depth"][b].cpu(),
                                        context=fr["frustum"]["context"][b].cpu(),
                                        proposals={k: v.cpu() for k, v in props[b].items()},
                                        depth_bins=tuple(fr["depth_bins"]), stride=fr["stride"]))
        device = batch["intrinsics"].device  # the images may not be loaded at all
        entries = [self._cache.get(t) for t in tokens]
        frames = entries[0]["depth"].shape[0]
        if self.num_frames is not None and frames < self.num_frames:
            raise ValueError(f"DORT: the detector cache {self._cache.cache_dir or '(in memory)'} holds {frames} "
                             f"frame(s) per sample but num_frames={self.num_frames}; give this frame count "
                             "its own cache_dir")
        frustum = {k: torch.stack([e[k] for e in entries]).to(device) for k in ("depth", "context")}
        return dict(dort_frustum=dict(frustum=frustum, depth_bins=entries[0]["depth_bins"],
                                      stride=entries[0]["stride"], own=False),
                    cached_proposals=[{k: v.to(device) for k, v in e["proposals"].items()} for e in entries])

    # ------------------------------------------------------------------ proposals
    def get_proposals(self, batch: dict, feats: dict, training: bool) -> list:
        """Proposals per sample in the feature frame (``bda`` applied: the frame of the frustum,
        ``gt_boxes`` and ``cam2ref``, where refinement happens).

        Args:
            batch: the collated batch; feats: from :meth:`extract_feat` (cached proposals are used
                when it holds them).
            training: add the noisy ground truth of ``proposal_source`` ``'noisy_gt' | 'both'``.

        Returns:
            list over B of dicts with ``boxes (K, 9)``, ``scores (K,)``, ``labels (K,)``.
        """
        props = []
        if "cached_proposals" in feats and self.proposal_source in ("detector", "both"):
            props = [dict(p) for p in feats["cached_proposals"]]
        elif not training or self.proposal_source in ("detector", "both"):
            with torch.no_grad():
                props = [dict(p) for p in self.proposal_detector.predict_raw(batch, feats)]
        if training and self.proposal_source in ("noisy_gt", "both"):
            with torch.no_grad():
                noisy = self.noisy_gt.predict_raw(batch)
            props = noisy if not props else [
                {k: torch.cat([a[k], b[k].to(a[k])]) for k in ("boxes", "scores", "labels")}
                for a, b in zip(props, noisy)]
        return props

    def select_proposals(self, proposals: list) -> tuple:
        """Top ``max_proposals`` of each sample.

        Returns:
            flat ``boxes (R, 9)`` float32, ``labels (R,)``, ``batch_idx (R,)`` (the sample of each),
            and ``chosen``: list over B of each sample's chosen indices into its proposals.
        """
        boxes, labels, batch_idx, chosen = [], [], [], []
        for b, p in enumerate(proposals):
            order = p["scores"].argsort(descending=True)[: self.max_proposals]
            chosen.append(order)
            boxes.append(p["boxes"][order].float())
            labels.append(p["labels"][order])
            batch_idx.append(torch.full((len(order),), b, dtype=torch.long, device=p["boxes"].device))
        return torch.cat(boxes), torch.cat(labels), torch.cat(batch_idx), chosen

    def assign_targets(self, boxes: torch.Tensor, labels: torch.Tensor, batch_idx: torch.Tensor,
                       batch: dict) -> tuple:
        """Ground-truth targets of flat proposals (from :meth:`select_proposals`) by the
        ``assigner``: ``targets (R, 9)`` and ``matched (R,)`` bool."""
        return self.assigner.assign(boxes, labels, batch_idx, batch["gt_boxes"], batch["gt_labels"])

    # ------------------------------------------------------------------ refinement
    def _frames_used(self, frustum: dict, batch: dict) -> tuple:
        """The frustum and the batch's per-frame tensors cut to the first ``num_frames`` frames."""
        n = self.num_frames
        if n is None:
            return frustum, batch
        per_frame = ("cam2ref", "ref2cur", "intrinsics", "ida", "time_offsets", "frame_valid")
        return ({k: v[:, :n] for k, v in frustum.items()},
                dict(batch, **{k: batch[k][:, :n] for k in per_frame if k in batch}))

    def refine(self, boxes: torch.Tensor, batch_idx: torch.Tensor, feats: dict, batch: dict,
               gt_velocity: torch.Tensor | None = None, motion: str | None = None,
               gt_rows: torch.Tensor | None = None) -> tuple:
        """``num_iters`` refinements of flat boxes (R, 9) in the feature frame.

        Args:
            boxes, batch_idx: from :meth:`select_proposals`.
            feats: with ``dort_frustum`` (:meth:`extract_feat`).
            gt_velocity: (R, 2) for the RoI extractor's ``motion='gt'``.
            motion: the object motion of the warp, None: the RoI extractor's own.
            gt_rows: (R,) bool, boxes warped by ``gt_velocity`` whatever the motion.

        Returns:
            the final boxes (R, 9) and the head's per-iteration dicts
            (:meth:`RecurrentRefineHead.forward`).
        """
        fr = feats["dort_frustum"]
        frustum, batch = self._frames_used(fr["frustum"], batch)
        def extractor(roi_extractor):
            if roi_extractor is None:
                return None
            return lambda b: roi_extractor(b, batch_idx, frustum, batch, fr["depth_bins"], fr["stride"],
                                           gt_velocity=gt_velocity, motion=motion, gt_rows=gt_rows)[0]
        # A volume turned to its camera (or heading) predicts residuals in its own axes.
        axes_of = None if self.roi_extractor.axes == "ego" else \
            (lambda b: self.roi_extractor.grid_yaw(b, batch["cam2ref"][batch_idx, 0]))  # noqa: E731
        time_offsets = batch["time_offsets"].to(boxes)[batch_idx]
        frame_valid = batch["frame_valid"].to(boxes.device)[batch_idx]
        return self.refine_head(boxes, extractor(self.roi_extractor), time_offsets, frame_valid, self.num_iters,
                                axes_of, extract_coarse=extractor(self.coarse_roi_extractor))

    def loss(self, batch: dict, feats: dict | None = None) -> dict:
        feats = feats or self.extract_feat(batch)
        proposals = self.get_proposals(batch, feats, training=True)
        boxes, labels, batch_idx, _ = self.select_proposals(proposals)
        targets, matched = self.assign_targets(boxes, labels, batch_idx, batch)
        num_matched = matched.float().sum()
        if bool(matched.any()):
            # Only matched proposals have targets: refining the others would cost as much and
            # teach nothing (they are about three quarters of the demo detector's top 50).
            boxes, batch_idx, targets = boxes[matched], batch_idx[matched], targets[matched]
            matched = matched[matched]
            if self.proposal_jitter is not None:
                boxes = self.proposal_jitter(boxes, targets)
        motion = self.train_motion or self.roi_extractor.motion
        gt_velocity = targets[:, 7:9] if motion == "gt" else None
        gt_rows = None
        if self.train_gt_motion_prob and bool(matched.any()):
            # Scheduled sampling: these proposals see past volumes lined up by the true motion.
            gt_rows = torch.rand(boxes.shape[0], device=boxes.device) < self.train_gt_motion_prob
            gt_velocity = targets[:, 7:9]
        _, iterations = self.refine(boxes, batch_idx, feats, batch, gt_velocity, motion, gt_rows)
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

    def predict_raw(self, batch: dict, feats: dict | None = None) -> list:
        """Refined boxes per sample in the feature frame (``bda`` applied), the proposals'
        ``scores`` and ``labels``; the proposals beyond ``max_proposals`` pass through.
        ``sigmas (K, 9)`` is the predicted uncertainty of each refined box
        (:meth:`RecurrentRefineHead.refined_sigma`; metres and m/s for position and velocity), NaN
        for the boxes that were not refined (the tracker then uses its own noise model)."""
        feats = feats or self.extract_feat(batch)
        proposals = self.get_proposals(batch, feats, training=False)
        boxes, labels, batch_idx, chosen = self.select_proposals(proposals)
        gt_velocity = None
        if self.roi_extractor.motion == "gt":
            targets, matched = self.assign_targets(boxes, labels, batch_idx, batch)
            gt_velocity = torch.where(matched[:, None], targets[:, 7:9], boxes[:, 7:9])
        refined, iterations = self.refine(boxes, batch_idx, feats, batch, gt_velocity)
        sigma = (self.refine_head.refined_sigma(iterations[-1]) if iterations
                 else refined.new_full(refined.shape, float("nan")))
        out = []
        for b, (p, order) in enumerate(zip(proposals, chosen)):
            result = {k: v.clone() for k, v in p.items() if k in ("boxes", "scores", "labels")}
            result["boxes"][order] = refined[batch_idx == b].to(result["boxes"])
            result["sigmas"] = result["boxes"].new_full(result["boxes"].shape, float("nan"))
            result["sigmas"][order] = sigma[batch_idx == b].to(result["boxes"])
            out.append(result)
        return out
