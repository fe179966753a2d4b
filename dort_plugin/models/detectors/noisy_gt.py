"""``NoisyGTProposals``: ground-truth boxes perturbed by configurable noise, as a proposal detector.

It stands in for a trained detector in ablations (how much does DORT recover from a given
centre, depth, size, yaw or velocity error?) and is the worked example of registering a custom
proposal detector (``docs/custom_detector.md``). For each sample it

1. drops each ground-truth box with probability ``drop_rate``;
2. moves the centre along the viewing ray of the nearest camera (the camera centre closest to
   the box centre, from ``cam2ref`` of the current frame) by ``N(0, depth_std + depth_rel_std *
   distance)`` metres: the dominant error of camera detectors;
3. adds ``N(0, center_std)`` to x and y (BEV);
4. scales each of ``l, w, h`` by ``exp(N(0, size_std))`` (log-normal: sizes stay positive);
5. adds ``N(0, yaw_std)`` to the yaw (wrapped) and ``N(0, velocity_std)`` to ``vx, vy``
   (a NaN ground-truth velocity counts as 0);
6. adds ``Poisson(false_rate * M)`` false boxes (``M`` ground-truth boxes): the class and size
   of a random ground-truth box, a uniform position in ``false_range``, the height of that box,
   a uniform yaw, zero velocity, a score uniform in ``false_score_range``.

The score of a perturbed box is ``max_score * exp(-0.5 * mean(z^2))`` over its standard-normal
draws ``z`` (of the noise terms with a non-zero std): less-perturbed boxes score higher.

The noise is seeded by ``seed``, the sample token (``metas[b]['sample_token']``, hashed with
SHA-256, not Python's salted ``hash``) and the epoch (:meth:`set_epoch`, which the runner calls at
each training epoch; 0 otherwise), so a sample gets the same proposals in every run, batch and
process, and new ones each training epoch (augmentation that still resumes exactly). It needs
ground truth at test time too: test pipelines must load the annotations (``LoadAnnotations3D``)
when this detector is used.

Its only parameter is a dummy scalar, so that optimiser builders get a non-empty parameter list;
``loss`` returns ``loss_dummy = 0 * dummy``. Optionally (``backbone``/``neck``) it also computes
image features, so that a wrapper that reuses its proposal detector's ``img_feats`` (DORT) can run
on noisy ground truth.
"""
from __future__ import annotations

import hashlib
import math

import torch
from torch import nn

from dort_plugin.models.base_detector import BaseDetector
from dort_plugin.registry import MODELS
from dort_plugin.structures.boxes import limit_yaw

from .pgd import image_features, require

GT_HINT = "NoisyGTProposals perturbs ground truth: the test pipeline must load annotations (LoadAnnotations3D)"


def sample_generator(seed: int, token: str, epoch: int = 0) -> torch.Generator:
    """A CPU generator seeded by ``seed``, the sample ``token`` and ``epoch`` (stable across
    processes; epoch 0 keeps the seeds of the epoch-free scheme)."""
    key = f"{seed}/{token}" if epoch == 0 else f"{seed}/{epoch}/{token}"
    digest = hashlib.sha256(key.encode()).digest()
    return torch.Generator().manual_seed(int.from_bytes(digest[:8], "little") & (2 ** 63 - 1))


@MODELS.register_module()
class NoisyGTProposals(BaseDetector):
    """Ground truth with noise, dropped and false boxes (see the module docstring).

    Args:
        center_std: BEV (x, y) centre noise std, metres.
        depth_std: noise std along the nearest camera's viewing ray, metres.
        depth_rel_std: extra depth std per metre of distance to that camera.
        size_std: std of the log-scale factor of each of ``l, w, h``.
        yaw_std: yaw noise std, radians.
        velocity_std: std of the noise on ``vx`` and ``vy``, m/s.
        drop_rate: probability that a ground-truth box is dropped.
        false_rate: expected false boxes per ground-truth box.
        false_range: ``(x_min, y_min, x_max, y_max)`` of false boxes, reference frame (m).
        false_score_range: ``(low, high)`` of the uniform score of false boxes.
        max_score: score of an unperturbed box.
        seed: combined with each sample token.
        backbone, neck: optional image feature extractor (``extract_feat`` then returns
            ``img_feats`` at ``stride``); without them ``extract_feat`` returns ``{}``.
        stride: stride of the neck's output map (with ``backbone``).
    """

    def __init__(self, center_std: float = 0.3, depth_std: float = 0.5, depth_rel_std: float = 0.0,
                 size_std: float = 0.05, yaw_std: float = 0.1, velocity_std: float = 0.3,
                 drop_rate: float = 0.1, false_rate: float = 0.1,
                 false_range=(-51.2, -51.2, 51.2, 51.2), false_score_range=(0.05, 0.3),
                 max_score: float = 0.95, seed: int = 0, backbone: dict | None = None,
                 neck: dict | None = None, stride: int = 16):
        super().__init__()
        stds = dict(center_std=center_std, depth_std=depth_std, depth_rel_std=depth_rel_std,
                    size_std=size_std, yaw_std=yaw_std, velocity_std=velocity_std, false_rate=false_rate)
        for name, value in stds.items():
            if value < 0:
                raise ValueError(f"NoisyGTProposals: {name}={value} must be >= 0")
        if not 0 <= drop_rate <= 1:
            raise ValueError(f"NoisyGTProposals: drop_rate={drop_rate} must lie in [0, 1]")
        self.center_std, self.depth_std, self.depth_rel_std = center_std, depth_std, depth_rel_std
        self.size_std, self.yaw_std, self.velocity_std = size_std, yaw_std, velocity_std
        self.drop_rate, self.false_rate = float(drop_rate), float(false_rate)
        self.false_range = tuple(float(v) for v in false_range)
        self.false_score_range = tuple(float(v) for v in false_score_range)
        self.max_score, self.seed = max_score, seed
        self.epoch = 0
        # Optimisers refuse an empty parameter list; this one never changes (zero gradient).
        self.dummy = nn.Parameter(torch.zeros(()))
        self.backbone = MODELS.build(backbone) if backbone is not None else None
        self.neck = MODELS.build(neck) if neck is not None else None
        self.stride = stride

    def set_epoch(self, epoch: int) -> None:
        """Draws new noise from this training epoch on (the runner calls it every epoch)."""
        self.epoch = int(epoch)

    def extract_feat(self, batch: dict) -> dict:
        """``img_feats (B, T, N, C, h, w)`` and ``stride`` with a backbone, else ``{}``."""
        if self.backbone is None:
            return {}
        (img_feats,) = image_features(self.backbone, self.neck, batch, (self.stride,), "NoisyGTProposals")
        return dict(img_feats=img_feats, stride=self.stride)

    def loss(self, batch: dict, feats: dict | None = None) -> dict:
        """Nothing to learn: ``loss_dummy`` is zero (with a gradient path to the dummy)."""
        return dict(loss_dummy=self.dummy * 0.0)

    def predict_raw(self, batch: dict, feats: dict | None = None) -> list:
        """Noisy proposals of every sample, in the feature frame of ``gt_boxes`` (``bda``
        applied; :meth:`BaseDetector.predict` undoes it).

        Returns:
            list over B of dicts: ``boxes (K, 9)``, ``scores (K,)``, ``labels (K,)`` sorted by
            descending score, and ``gt_indices (K,)`` int64: the ground-truth box each proposal
            comes from, -1 for false boxes.
        """
        gt_boxes = require(batch, "gt_boxes", "NoisyGTProposals", GT_HINT)
        gt_labels = require(batch, "gt_labels", "NoisyGTProposals", GT_HINT)
        metas = require(batch, "metas", "NoisyGTProposals")
        needs_rays = self.depth_std > 0 or self.depth_rel_std > 0
        cam2ref = require(batch, "cam2ref", "NoisyGTProposals") if needs_rays else None
        results = []
        for b, (boxes, labels) in enumerate(zip(gt_boxes, gt_labels)):
            token = metas[b].get("sample_token")
            if token is None:
                raise KeyError(f"NoisyGTProposals: metas[{b}] has no 'sample_token' (needed to seed the noise)")
            centres = cam2ref[b, 0, :, :3, 3] if needs_rays else None
            out = self._perturb(boxes, labels, centres, sample_generator(self.seed, token, self.epoch))
            order = out["scores"].argsort(descending=True)
            results.append({k: v[order] for k, v in out.items()})
        return results

    def _perturb(self, gt: torch.Tensor, labels: torch.Tensor, cam_centres: torch.Tensor | None,
                 gen: torch.Generator) -> dict:
        """Noisy, dropped and false boxes of one sample.

        Args:
            gt: (M, 9) ground truth; labels: (M,); cam_centres: (N, 3) camera centres in the same
                frame (None when there is no depth noise); gen: the sample's CPU generator.
        """
        device = gt.device
        gt = gt.detach().float().cpu()
        M = gt.shape[0]

        def normal(*shape):
            return torch.randn(*shape, generator=gen)

        # Every draw happens whatever the stds, so one setting does not shift another's noise.
        keep = torch.rand(M, generator=gen) >= self.drop_rate
        z_depth, z_centre, z_size = normal(M), normal(M, 2), normal(M, 3)
        z_yaw, z_velo = normal(M), normal(M, 2)

        boxes = torch.nan_to_num(gt.clone(), nan=0.0)
        if cam_centres is not None and M:
            cams = cam_centres.detach().float().cpu()
            rel = boxes[:, None, :3] - cams[None]                               # (M, N, 3)
            dist, nearest = rel.norm(dim=-1).min(dim=1)
            ray = rel[torch.arange(M), nearest] / dist.clamp(min=1e-6)[:, None]
            sigma = self.depth_std + self.depth_rel_std * dist
            boxes[:, :3] += (z_depth * sigma)[:, None] * ray
        boxes[:, :2] += z_centre * self.center_std
        boxes[:, 3:6] *= torch.exp(z_size * self.size_std)
        boxes[:, 6] = limit_yaw(boxes[:, 6] + z_yaw * self.yaw_std)
        boxes[:, 7:9] += z_velo * self.velocity_std

        draws = [(z_depth[:, None], self.depth_std + self.depth_rel_std), (z_centre, self.center_std),
                 (z_size, self.size_std), (z_yaw[:, None], self.yaw_std), (z_velo, self.velocity_std)]
        active = [z for z, std in draws if std > 0]
        mean_z2 = torch.cat(active, dim=1).pow(2).mean(dim=1) if active else torch.zeros(M)
        scores = self.max_score * torch.exp(-0.5 * mean_z2)

        false_boxes, false_labels, false_scores = self._false_boxes(gt, labels.cpu(), gen)
        return dict(
            boxes=torch.cat([boxes[keep], false_boxes]).to(device),
            scores=torch.cat([scores[keep], false_scores]).to(device),
            labels=torch.cat([labels.cpu()[keep], false_labels]).long().to(device),
            gt_indices=torch.cat([torch.nonzero(keep)[:, 0], torch.full((len(false_boxes),), -1)]).to(device),
        )

    def _false_boxes(self, gt: torch.Tensor, labels: torch.Tensor, gen: torch.Generator) -> tuple:
        """``Poisson(false_rate * M)`` boxes shaped like random ground-truth boxes at random places."""
        M = gt.shape[0]
        count = int(torch.poisson(torch.tensor([self.false_rate * M]), generator=gen).item()) if M else 0
        src = torch.randint(0, max(M, 1), (count,), generator=gen)
        x0, y0, x1, y1 = self.false_range
        lo, hi = self.false_score_range
        boxes = torch.zeros(count, 9)
        if count:
            boxes[:, 0] = x0 + (x1 - x0) * torch.rand(count, generator=gen)
            boxes[:, 1] = y0 + (y1 - y0) * torch.rand(count, generator=gen)
            boxes[:, 2:6] = gt[src, 2:6]
            boxes[:, 6] = limit_yaw(2 * math.pi * torch.rand(count, generator=gen))
        scores = lo + (hi - lo) * torch.rand(count, generator=gen)
        return boxes, labels[src] if count else labels[:0], scores
