"""``RecurrentRefineHead``: DORT's recurrent refinement of boxes and motion (paper Sec. 4.3).

Each iteration extracts the local volumes of the current box estimates in every frame, builds one
cost volume per frame ``[V_t(p), V_{t-Δt}(T_obj T_ego p)]`` (for the current frame its own volume,
``[V_t, V_t]``; a constant channel carries Δt so the net can turn displacement into velocity),
optionally adds their per-cell feature correlation (``cost='concat_corr'``) or a local correlation
over displacements (``cost='concat_search'``), predicts per-frame
residuals with a Laplacian uncertainty, fuses them (Eq. 9), and updates the boxes. The past boxes follow
from the updated velocity by constant velocity inside the extractor.
Boxes are detached between iterations, as RAFT does, so each iteration learns to improve the
estimate it is given. The score of a refined box is the proposal's score (not learned).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from dort_plugin.registry import MODELS, TASK_UTILS

from .cost_volume import CostVolume, search_correlation
from .fusion import FUSIONS, fuse_estimates, fusion_weights
from .refine_net import DecoupledRefineNet, RefineNet

COSTS = ("concat", "concat_corr", "concat_search")
UPDATES = ("replace", "kalman")


def kalman_step(box_var: torch.Tensor, var: torch.Tensor, damped: torch.Tensor):
    """The gain of a new estimate of variance ``var`` (R, A) for boxes of variance ``box_var``
    (R, A; inf: a proposal, which has none), and the refined boxes' variance. Attributes outside
    ``damped`` (A,) bool, and proposals, take the whole estimate (gain 1, variance ``var``)."""
    damped = damped & ~torch.isinf(box_var)
    gain = torch.where(damped, box_var / (box_var + var), torch.ones_like(var))
    return gain, torch.where(damped, box_var * var / (box_var + var), var)


@MODELS.register_module()
class RecurrentRefineHead(nn.Module):
    """Recurrent box/motion refinement from local cost volumes.

    Args:
        in_channels: channels C of one local volume (the frustum's context channels).
        block_channels: RefineNet residual-block channels (paper: 256, 256, 256, 64, 64, 64).
        mlp_channels: hidden widths of RefineNet's 4-layer MLP.
        fusion: ``'softmax_neg_sigma' | 'inverse_variance' | 'paper'`` (see ``fusion.py``).
        loss_refine: config of the loss on the per-frame residuals and their log σ (``MODELS``),
            summed over the iterations: ``LaplacianLoss`` (paper Eq. 8; its ``beta=1`` gives the
            residuals L1's gradients, ``attribute_weights`` weighs the 9 attributes).
        coder: the residual coder config (``TASK_UTILS``, ``models/coders/``).
        pooling: RefineNet's spatial pooling, ``'flatten' | 'mean'`` (see ``refine_net.py``).
        spatial_size: (Y, X) cells of the local volume (DORT fills it in from its RoI extractor).
        cost: ``'concat'`` (the paper: the two volumes side by side) or ``'concat_corr'``, which
            adds one channel, the cosine similarity of the two volumes' features in each cell.
            The lifted features are depth probability x context, so the cosine cancels the depth
            weight and compares what the two frames' cameras see at that point: high where the
            point lies on a surface seen in both frames (a learned-free triangulation cue, as in
            plane-sweep stereo), which a concatenation has to learn to multiply out.
            ``'concat_search'`` adds ``(2 search_radius + 1)^2`` channels instead: the cosine of each
            current cell with the frame's cells displaced by up to ``search_radius`` cells in Y and X
            (``cost_volume.search_correlation``). A past frame warped by a wrong motion shows the
            object displaced by the motion's error x Δt; these channels hold the products of the
            features of cells that far apart, which a concatenation has to learn to form, so the
            displacement (hence the velocity residual) can be read directly. Measured: worse
            (docs/results.md, "Lever 4"); kept as an option.
        search_radius: the largest displacement in cells of ``cost='concat_search'``.
        attribute_groups: ``None`` (the paper: one RefineNet predicts all 9 residuals) or disjoint
            tuples of attribute indices covering 0..8, each group with its own RefineNet
            (``DecoupledRefineNet``), e.g. ``((0, 1), (2, 3, 4, 5, 6), (7, 8))``.
        num_3d_blocks: the first RefineNet blocks that are 3D convolutions on the whole volume
            (the paper's 2D/3D residual convolutions; 0: all 2D after averaging over height).
        coarse_iters: the first iterations that refine from coarser, larger local volumes (DORT's
            ``coarse_grid``) with a RefineNet of their own (``coarse_net``), before the paper's
            fine ones; 0 (the paper): none. The idea: with a poor initial velocity, an object that
            moves more than the fine volume's half-width between frames is outside its past volume.
            Measured: no better velocity (docs/results.md, "Lever 5"); kept as an option.
        coarse_spatial_size: (Y, X) cells of the coarse volumes (DORT fills it in).
        update: how an iteration's fused residual moves the box. ``'replace'`` (the paper): by the
            whole residual. ``'kalman'``: by ``K Δ`` per attribute, ``K = σ_b² / (σ_b² + σ²)``,
            where σ is the iteration's fused σ and σ_b that of the box it started from (infinite
            for the proposal, so the first iteration moves it fully; afterwards the Kalman
            posterior ``σ_b² σ² / (σ_b² + σ²)``). An estimate the net is less sure of than of the
            box it refines moves it less; the point is the later iterations, which add noise to
            boxes that are already good (docs/results.md, "Lever 8").
        kalman_attributes: the attributes ``'kalman'`` damps (indices into ``x, y, z, l, w, h, yaw,
            vx, vy``); the others move by their whole residual. Default: all nine.
    """

    def __init__(self, in_channels: int, block_channels=(256, 256, 256, 64, 64, 64),
                 mlp_channels=(256, 128, 64), fusion: str = "softmax_neg_sigma",
                 loss_refine=dict(type="LaplacianLoss"), coder=dict(type="BoxResidualCoder"),
                 pooling: str = "flatten", spatial_size=None, cost: str = "concat",
                 attribute_groups=None, num_3d_blocks: int = 0, search_radius: int = 3,
                 coarse_iters: int = 0, coarse_spatial_size=None, update: str = "replace",
                 kalman_attributes=tuple(range(9))):
        super().__init__()
        if update not in UPDATES:
            raise ValueError(f"RecurrentRefineHead: update must be one of {UPDATES}, got {update!r}")
        self.update = update
        if not set(kalman_attributes) <= set(range(9)):
            raise ValueError(f"RecurrentRefineHead: kalman_attributes must be indices in 0..8, "
                             f"got {kalman_attributes!r}")
        self.register_buffer("kalman_mask", torch.zeros(9, dtype=torch.bool), persistent=False)
        self.kalman_mask[list(kalman_attributes)] = True
        if not (isinstance(coarse_iters, int) and coarse_iters >= 0):
            raise ValueError(f"RecurrentRefineHead: coarse_iters must be a whole number >= 0, got {coarse_iters!r}")
        if coarse_iters and pooling == "flatten" and coarse_spatial_size is None:
            raise ValueError("RecurrentRefineHead: coarse_iters > 0 needs coarse_spatial_size=(Y, X) of the "
                             "coarse volumes (DORT's coarse_grid)")
        if cost not in COSTS:
            raise ValueError(f"RecurrentRefineHead: cost must be one of {COSTS}, got {cost!r}")
        if cost == "concat_search" and not (isinstance(search_radius, int) and search_radius >= 1):
            raise ValueError(f"RecurrentRefineHead: search_radius must be a whole number of cells >= 1, "
                             f"got {search_radius!r}")
        self.cost, self.search_radius = cost, search_radius
        if fusion not in FUSIONS:
            raise ValueError(f"RecurrentRefineHead: fusion must be one of {FUSIONS}, got {fusion!r}")
        self.coder = TASK_UTILS.build(coder)
        extra_channels = {"concat": 0, "concat_corr": 1, "concat_search": (2 * search_radius + 1) ** 2}[cost]
        cost_channels = 2 * in_channels + 1 + extra_channels
        net_args = dict(block_channels=block_channels, mlp_channels=mlp_channels,
                        code_size=self.coder.code_size, pooling=pooling, spatial_size=spatial_size,
                        num_3d_blocks=num_3d_blocks)
        def build_net(**args):
            return (RefineNet(cost_channels, **args) if attribute_groups is None
                    else DecoupledRefineNet(cost_channels, attribute_groups, **args))
        self.net = build_net(**net_args)
        self.coarse_iters = coarse_iters
        self.coarse_net = build_net(**dict(net_args, spatial_size=coarse_spatial_size)) if coarse_iters else None
        self.fusion = fusion
        self.loss_refine = MODELS.build(loss_refine)

    def cost_parts(self, volumes: torch.Tensor, time_offsets: torch.Tensor) -> CostVolume:
        """(R, T, C, Z, Y, X) volumes and (R, T) Δt -> the R x T cost volumes, in their parts."""
        extra = None
        if self.cost == "concat_corr":
            extra = F.cosine_similarity(volumes[:, :1].expand_as(volumes), volumes, dim=2, eps=1e-6)[:, :, None]
        elif self.cost == "concat_search":
            extra = search_correlation(volumes, self.search_radius)
        return CostVolume(volumes, time_offsets, extra)

    def cost_volumes(self, volumes: torch.Tensor, time_offsets: torch.Tensor) -> torch.Tensor:
        """(R, T, C, Z, Y, X) volumes and (R, T) Δt -> (R * T, 2C + 1 [+ E], Z, Y, X) cost volumes."""
        return self.cost_parts(volumes, time_offsets).dense()

    def refine_once(self, boxes, volumes, time_offsets, frame_valid, axes_yaw=None, net=None, gain=None):
        """One iteration: per-frame residuals and log σ (R, T, 9), and the fused update
        (residuals in the volumes' axes, turned by ``axes_yaw`` (R,) from the reference frame's).
        ``net``: the RefineNet to use (default ``self.net``); ``gain``: optional ``(R, 9) fused
        σ -> (R, 9)`` factors of the fused residual (``update='kalman'``)."""
        R, T = volumes.shape[:2]
        # In parts: RefineNet's first convolutions read them without the concatenation (cost_volume.py).
        residuals, log_sigma = (self.net if net is None else net)(self.cost_parts(volumes, time_offsets))
        code = self.coder.code_size
        residuals, log_sigma = residuals.view(R, T, code), log_sigma.view(R, T, code)
        fused = fuse_estimates(residuals, log_sigma, frame_valid, self.fusion)
        if gain is not None:
            fused = gain(self.fused_sigma(dict(log_sigma=log_sigma, mask=frame_valid[..., None]))) * fused
        return residuals, log_sigma, self.coder.decode(boxes, fused, axes_yaw)

    def forward(self, boxes, extract, time_offsets, frame_valid, num_iters: int = 3, axes_of=None,
                extract_coarse=None):
        """Refines boxes ``num_iters`` times (the first ``coarse_iters`` of them on coarse volumes).

        Args:
            boxes: (R, 9) proposals in the current reference frame.
            extract: ``boxes (R, 9) -> volumes (R, T, C, Z, Y, X)`` (the RoI extractor bound to
                this batch's frustum and matrices).
            time_offsets: (R, T) seconds from each frame to the current one.
            frame_valid: (R, T) bool.
            num_iters: refinement iterations.
            axes_of: optional ``boxes (R, 9) -> (R,)`` heading of each box's volume axes (the
                extractor's ``grid_yaw``); the BEV position and velocity residuals are then
                predicted in those axes. None: the volumes are in the reference frame's axes.
            extract_coarse: like ``extract``, the coarse volumes (required when ``coarse_iters`` > 0;
                their axes are those of ``axes_of``).

        Returns:
            final boxes (R, 9) and a list of per-iteration dicts (``boxes`` the iteration started
            from, ``residuals``, ``log_sigma`` (R, T, 9), ``mask`` (R, T, 9), ``refined``,
            ``axes_yaw`` (R,) or None).
        """
        if self.coarse_iters and extract_coarse is None:
            raise ValueError("RecurrentRefineHead: coarse_iters > 0 needs extract_coarse (DORT's coarse_grid)")
        iterations = []
        if boxes.shape[0] == 0:  # a batch without proposals: nothing to refine
            return boxes, iterations
        frame_valid = frame_valid.clone()
        frame_valid[:, 0] = True  # the current frame's own estimate always exists
        box_var = torch.full_like(boxes, float("inf"))  # σ_b² of the boxes an iteration starts from

        def kalman_gain(fused_sigma):
            nonlocal box_var
            gain, box_var = kalman_step(box_var, fused_sigma.detach() ** 2, self.kalman_mask)
            return gain

        for i in range(num_iters):
            coarse = i < self.coarse_iters
            volumes = (extract_coarse if coarse else extract)(boxes)
            axes_yaw = None if axes_of is None else axes_of(boxes)
            residuals, log_sigma, refined = self.refine_once(boxes, volumes, time_offsets, frame_valid, axes_yaw,
                                                             self.coarse_net if coarse else self.net,
                                                             kalman_gain if self.update == "kalman" else None)
            iterations.append(dict(boxes=boxes, residuals=residuals, log_sigma=log_sigma, refined=refined,
                                   mask=frame_valid[..., None].expand_as(residuals), axes_yaw=axes_yaw))
            if self.update == "kalman":
                iterations[-1]["posterior_sigma"] = box_var.sqrt()  # the refined box's, after the step
            boxes = refined.detach()
        return boxes, iterations

    def fused_sigma(self, iteration: dict) -> torch.Tensor:
        """Predicted uncertainty (R, 9) of an iteration's fused update: the per-frame σ averaged
        with the fusion weights (under ``update='replace'``, the refined box's: :meth:`refined_sigma`)."""
        valid = iteration["mask"][..., 0]
        weights = fusion_weights(iteration["log_sigma"], valid, self.fusion)
        return (weights * iteration["log_sigma"].exp()).sum(dim=1)

    def refined_sigma(self, iteration: dict) -> torch.Tensor:
        """Predicted uncertainty (R, 9) of an iteration's refined boxes: with ``update='kalman'``
        the Kalman posterior, smaller than the estimate's own σ where the box kept its prior;
        otherwise the fused σ (the refined box is the estimate)."""
        return iteration["posterior_sigma"] if "posterior_sigma" in iteration else self.fused_sigma(iteration)

    def loss(self, iterations, targets: torch.Tensor, matched: torch.Tensor) -> dict:
        """``loss_refine`` summed over iterations (equal weights, paper Sec. 4.3.2) for the
        proposals matched to ground truth; the targets are re-encoded against the boxes each
        iteration started from.

        Args:
            iterations: from :meth:`forward`.
            targets: (R, 9) matched ground-truth boxes (rows of unmatched proposals are ignored;
                NaN velocities are ignored per attribute).
            matched: (R,) bool.
        """
        if not bool(matched.any()):
            # Zero, but still connected to the head's outputs when there are any.
            zero = sum((it["residuals"].sum() * 0 for it in iterations), targets.new_zeros(()))
            return {"loss_refine": zero}
        target = targets[matched]
        loss = 0.0
        for it in iterations:
            residuals = it["residuals"][matched]
            axes_yaw = it.get("axes_yaw")
            encoded = self.coder.encode(it["boxes"][matched], target,
                                        None if axes_yaw is None else axes_yaw[matched])
            encoded = encoded[:, None].expand_as(residuals)
            loss = loss + self.loss_refine(residuals, it["log_sigma"][matched], encoded, it["mask"][matched])
        return {"loss_refine": loss}
