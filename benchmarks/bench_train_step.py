"""Training throughput of the synthetic configs: FLOPs, compute, data loading, against the GEMM rate.

For each config (the BEVDepth and PGD detectors, and DORT around the BEVDepth detector with its
outputs cached, as the demo trains it: ``dort_plugin.demo.dort_config`` / ``fill_detector_cache``)
the table gives

* GFLOP: one training step (forward + backward) counted by ``torch.utils.flop_counter`` (matrix
  products and convolutions, a multiply-add = 2 FLOPs);
* compute s: the median step (forward, backward, clipping, optimiser) on batches held in memory
  (the loader-fed iterations' own batches, stepped again);
* GFLOP/s and its share of the GEMM rate: the fp32 rate of a square matmul (``--gemm-size``)
  measured in the same process, between the steps;
* iter s: the median iteration of a training loop fed by the config's own loader (its
  ``num_workers``), so the loader's worker competes for the same cores as it does in training;
* data lost: ``1 - compute / iter``, the share of an iteration lost to data loading;
* wait s: the median time a loader-fed iteration waits for its batch (the rest of ``iter s`` is
  the step). With the worker at the lowest priority and the step's threads on every core, the
  worker runs mostly while the step waits for it, so this is about its CPU time per batch; a
  worker at the default priority slows the step instead (``[levers off]``);
* loader s: the median time to get a batch from the loader alone (nothing else running).

Absolute times follow the machine's load; the ratios are measured in one run, each repeat
interleaving the GEMM, the compute steps and the loader-fed iterations (medians over
``--repeats``), so a load that changes slowly affects all three alike. ``--baseline`` adds rows
with the throughput levers of docs/results.md switched off, for before/after ratios in one run;
a config's two rows alternate repeat by repeat. Before the timings each trainer's loader runs one
epoch: training workers persist, so their image cache (``LoadMultiViewImages(cache_mb=...)``) is
full, as in every epoch of a training run but its first.

    OMP_NUM_THREADS=2 python benchmarks/bench_train_step.py [--repeats 5] [--baseline] [--amp]
    python benchmarks/bench_train_step.py --levers [--repeats 9]  # each lever alone, interleaved

The synthetic dataset is generated in a temporary folder (``--root`` reuses one); DORT's detector
is untrained unless ``--detector-checkpoint`` names one. DORT trains on the proposals matched to a
ground truth only, and an untrained detector's proposals match by chance: its steps then cost
0.04-0.5 s, batch by batch, so its rows say little; name a trained detector for DORT's figures.
``--amp`` adds a ``[bf16 autocast]`` row per config: the same step under ``optim_wrapper.amp=True``
(bfloat16 autocast on the CPU, ``dort_plugin/engine/amp.py``), its GEMM rate a bfloat16 matmul's.
``--smoke`` runs the same code at tiny sizes (112x192 images, one repeat, with the ``--amp`` rows) so
the test suite keeps the benchmark running; its figures mean nothing.
"""
from __future__ import annotations

import argparse
import contextlib
import copy
import statistics
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from dort_plugin import demo  # noqa: E402
from dort_plugin.datasets.collate import collate  # noqa: E402
from dort_plugin.datasets.transforms import NormalizeMultiViewImages  # noqa: E402
from dort_plugin.datasets.transforms.depth import depth_map  # noqa: E402
from dort_plugin.datasets.transforms.formatting import uint8_channels_first  # noqa: E402
from dort_plugin.engine.amp import amp_dtype  # noqa: E402
from dort_plugin.engine.batch_transfer import WorkerCollate  # noqa: E402
from dort_plugin.engine.checkpoint import atomic_torch_save  # noqa: E402
from dort_plugin.engine.optim import build_optimizer  # noqa: E402
from dort_plugin.engine.runner import Runner, move_to_device  # noqa: E402
from dort_plugin.models.backbones.resnet import ChannelsLastMaxPool2d  # noqa: E402
from dort_plugin.models.refine_heads.recurrent_refine_head import RecurrentRefineHead  # noqa: E402
from dort_plugin.models.roi_extractors.frustum_sampling import frustum_corners  # noqa: E402
from dort_plugin.models.view_transformers import lss_view_transformer  # noqa: E402
from dort_plugin.models.view_transformers.lss_view_transformer import (  # noqa: E402
    LSSViewTransformer,
    frustum_points,
    lift_frustum,
)
from dort_plugin.models.view_transformers.voxel_pooling import grid_size, voxel_pool  # noqa: E402
from dort_plugin.registry import MODELS  # noqa: E402
from registry import Config  # noqa: E402

CONFIGS = {
    "bevdepth_r18_2key": REPO / "configs" / "bevdepth" / "bevdepth_r18_2key_synthetic.py",
    "pgd_r18": REPO / "configs" / "pgd" / "pgd_r18_synthetic.py",
    "dort_bevdepth_r18 (cached)": demo.DORT_CONFIG,
}
REFINEMENT_BASE = REPO / "configs" / "dort" / "_base_" / "refinement.py"
SMOKE_IMAGE = (192, 112)  # (width, height)


def gemm_gflops(size: int, dtype: torch.dtype = torch.float32) -> float:
    """GFLOP/s of one ``size``-cubed matmul in ``dtype`` (best of three, after a warm-up)."""
    a, b = torch.randn(size, size, dtype=dtype), torch.randn(size, size, dtype=dtype)
    a @ b
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - start)
    return 2 * size ** 3 / best / 1e9


class Trainer:
    """One training step as the runner does it (forward, under ``optim_wrapper.amp``'s autocast, sum
    of the ``loss`` keys, backward, clipping, optimiser step), for a model built by :class:`Runner`
    from a config. (A float16 run's loss scaling is left out: it costs next to nothing.)"""

    def __init__(self, cfg: Config, work_dir: Path):
        self.runner = Runner(cfg, work_dir=work_dir, seed=0, progress=False)
        self.model = self.runner.model.train()
        optim_cfg = dict(cfg.get("optim_wrapper", {}))
        self.optimizer = build_optimizer(self.model, optim_cfg.get("optimizer", dict(type="AdamW", lr=2e-4)))
        self.clip = optim_cfg.get("clip_grad")
        self.autocast = amp_dtype(optim_cfg, self.runner.device)
        self.loader = self.runner.build_dataloader(cfg.train_dataloader, train=True)
        self._batches = iter(self.loader)

    def next_batch(self) -> dict:
        """The loader's next batch, starting a new epoch when one ends (``self.restarted`` says so:
        nothing is prefetched for a new epoch's first batch, which no timing should include)."""
        self.restarted = False
        try:
            return next(self._batches)
        except StopIteration:
            self.restarted = True
            self._batches = iter(self.loader)
            return next(self._batches)

    def step(self, batch: dict) -> None:
        batch = move_to_device(batch, self.runner.device)
        with (torch.autocast(self.runner.device.type, dtype=self.autocast) if self.autocast is not None
              else contextlib.nullcontext()):
            losses = self.model(batch, mode="loss")
        loss = sum(v for k, v in losses.items() if "loss" in k)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.clip:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), **self.clip)
        self.optimizer.step()

    def step_gflop(self, batch: dict) -> float:
        counter = FlopCounterMode(display=False)
        with counter:
            self.step(batch)
        return counter.get_total_flops() / 1e9


class Measurement:
    """Interleaved timings of one trainer: the GEMM rate, the compute step, the loader-fed iteration
    and the loader alone (seconds per batch it produces); :meth:`round` adds one repeat of each.

    The compute steps run on batches fetched beforehand, new ones each repeat, so that compute and
    loader-fed iterations sample the same batches (DORT's work depends on the batch: it refines
    the proposals that match ground truth). The FLOPs are those of the first batch.
    """

    def __init__(self, trainer: Trainer):
        self.trainer = trainer
        # One epoch first, as a training run has had after its first: the workers persist, so
        # their image cache (LoadMultiViewImages(cache_mb=...)) is full when the timings start.
        for _ in range(len(trainer.loader)):
            trainer.next_batch()
        batch = trainer.next_batch()
        self.gflop = trainer.step_gflop(batch)
        trainer.step(batch)  # warm-up (allocator, lazy initialisation)
        self.gemm, self.compute, self.fed, self.wait, self.alone = [], [], [], [], []

    def round(self, steps: int, gemm_size: int) -> None:
        trainer = self.trainer
        # torch's prefetch_factor counts per worker
        prefetch = (trainer.loader.prefetch_factor or 0) * trainer.loader.num_workers
        # The GEMM rate in the step's own precision: float32, or the autocast dtype.
        self.gemm.append(gemm_gflops(gemm_size, trainer.autocast or torch.float32))
        for _ in range(prefetch):  # batches prefetched since the last round would come free
            trainer.next_batch()
        batches = []
        for _ in range(steps):
            start = time.perf_counter()
            batch = trainer.next_batch()
            waited = time.perf_counter() - start
            trainer.step(batch)
            batches.append(batch)
            if not trainer.restarted:
                self.fed.append(time.perf_counter() - start)
                self.wait.append(waited)
        # The compute on the same batches, held in memory: a step's cost follows its batch (DORT
        # refines only the proposals matched to a ground truth, 0.04-0.5 s a batch around an
        # untrained detector), so other batches would compare unlike with unlike.
        for batch in batches:
            start = time.perf_counter()
            trainer.step(batch)
            self.compute.append(time.perf_counter() - start)
        # The loader alone: the prefetched batches come at once, the others as fast as it makes them.
        start, restarted = time.perf_counter(), False
        for _ in range(steps + prefetch):
            trainer.next_batch()
            restarted |= trainer.restarted
        if not restarted:
            self.alone.append((time.perf_counter() - start) / steps)

    def row(self) -> dict:
        return dict(gflop=self.gflop, gemm=_median(self.gemm), compute=_median(self.compute),
                    iter=_median(self.fed), wait=_median(self.wait), loader=_median(self.alone))


def _median(values: list) -> float:
    return statistics.median(values) if values else float("nan")


def smoke_sizes(cfg: Config) -> None:
    """Resizes every image pipeline of ``cfg`` to the smoke dataset's images."""
    for key in ("train_dataloader", "val_dataloader", "test_dataloader"):
        if key in cfg:
            for t in cfg[key]["dataset"]["pipeline"]:
                if t["type"] == "ImageAug3D":
                    t["final_dim"] = (SMOKE_IMAGE[1], SMOKE_IMAGE[0])
                    t["resize_lim"] = (1.0, 1.0)


def build_config(name: str, root: Path, work: Path, smoke: bool, detector_checkpoint, baseline: bool) -> Config:
    """The named config on ``root``; DORT gets its detector's outputs cached beforehand."""
    det_cfg = demo.detector_config(root, work / "detector", iters=1)
    if smoke:
        smoke_sizes(det_cfg)
    if not name.startswith("dort"):
        cfg = Config.fromfile(str(CONFIGS[name]))
        demo._set_root(cfg, root)
        if baseline and name == "pgd_r18":  # PGD's pipeline before it dropped the depth targets
            cfg.train_dataloader.dataset.pipeline = copy.deepcopy(cfg.train_pipeline)
        if smoke:
            smoke_sizes(cfg)
        return apply_levers(cfg, baseline)
    if detector_checkpoint is None:
        detector_checkpoint = work / "untrained_detector.pth"
        if not detector_checkpoint.is_file():
            model = Runner(det_cfg, work_dir=work / "detector", seed=0, progress=False).model
            atomic_torch_save({"state_dict": model.state_dict()}, detector_checkpoint)
    demo.fill_detector_cache(demo.dort_config(det_cfg, detector_checkpoint, "pred", work / "dort", iters=1),
                             progress=False)
    # Built again once the cache is full, as the demo does: then it loads no images.
    return apply_levers(demo.dort_config(det_cfg, detector_checkpoint, "pred", work / "dort", iters=1), baseline)


def apply_levers(cfg: Config, baseline: bool) -> Config:
    """``baseline``: DORT's images loaded although its detector cache makes them unnecessary, and
    decoded every time (no image cache), the images normalised in the loader's worker, not in the
    model, and the depth targets per pixel, not per feature cell, and for every frame, not the
    current one alone (PGD's depth targets come back in :func:`build_config`)."""
    if baseline:
        for t in cfg.train_dataloader.dataset.pipeline:
            if t["type"] == "LoadMultiViewImages":
                t["with_images"] = True
                t["cache_mb"] = 0
            if t["type"] == "NormalizeMultiViewImages":
                t["in_model"] = False
            if t["type"] == "PointsToDepthTargets":
                t["downsample"] = 1
                t["num_frames"] = None
    return cfg


def _plain_normalise(self, img):
    """``NormalizeMultiViewImages`` before the table lookup: the formula on the whole array."""
    img = img.astype(np.float32)
    return ((img[..., ::-1] if self.to_rgb else img) - self.mean) / self.std


def _strided_channels_first(img):
    """``uint8_channels_first`` before opencv's split: numpy's strided copy."""
    return np.ascontiguousarray(np.moveaxis(img, -1, -3))


def _sorted_depth_map(uv, depth, height, width, downsample=1):
    """``depth_map`` before the unbuffered minimum: the points sorted by cell and depth."""
    h, w = height // downsample, width // downsample
    out = np.zeros((h, w), dtype=np.float32)
    cell = (np.floor(uv[:, 1]).astype(np.int64) // downsample) * w + np.floor(uv[:, 0]).astype(np.int64) // downsample
    order = np.lexsort((depth, cell))
    cell, depth = cell[order], depth[order]
    first = np.ones(len(cell), dtype=bool)
    first[1:] = cell[1:] != cell[:-1]
    out.reshape(-1)[cell[first]] = depth[first]
    return out


def _masked_voxel_pool(points, feats, xbound, ybound, zbound):
    """``voxel_pool`` before the dump cell: masked copies of the kept points and features."""
    b, p, c = feats.shape
    nx, ny = grid_size(xbound), grid_size(ybound)
    ix = torch.floor((points[..., 0] - xbound[0]) / xbound[2]).long()
    iy = torch.floor((points[..., 1] - ybound[0]) / ybound[2]).long()
    z = points[..., 2]
    keep = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny) & (z >= zbound[0]) & (z < zbound[1])
    flat = (torch.arange(b, device=points.device)[:, None].expand(b, p) * ny + iy) * nx + ix
    out = feats.new_zeros(b * ny * nx, c).index_add_(0, flat[keep], feats[keep])
    return out.view(b, ny, nx, c).permute(0, 3, 1, 2).contiguous()


def _strided_lift(depth, context):
    """``LSSViewTransformer.splat``'s outer product before the channels-last context: the product
    follows the permuted context's strides, so flattening it for the pooling copies it."""
    return depth[..., None] * context.permute(0, 1, 3, 4, 2)[:, :, None]


@contextlib.contextmanager
def levers_off(baseline: bool):
    """With ``baseline``, the code paths the levers replaced (docs/results.md): the plain
    normalisation, the masked voxel pooling, the strided lift, loader workers at the default
    priority, RefineNet on the concatenated cost volumes, the local volume's samples gathered
    corner by corner, then averaged over cameras by ``index_add``, the ResNet stem's max pool on
    the NCHW tensor, the uint8 images made channels-first by numpy's strided copy, the depth
    targets' nearest point per cell found by sorting, and every tensor of a worker's batch in
    shared memory (:class:`WorkerCollate` off)."""
    if not baseline:
        yield
        return
    with mock.patch.object(NormalizeMultiViewImages, "_normalise", _plain_normalise), \
            mock.patch("dort_plugin.models.view_transformers.lss_view_transformer.voxel_pool", _masked_voxel_pool), \
            mock.patch("dort_plugin.engine.runner.lowest_priority", None), \
            mock.patch("dort_plugin.engine.runner.WorkerCollate", lambda collate_fn: collate_fn), \
            mock.patch.object(LSSViewTransformer, "splat", _strided_splat), \
            mock.patch.object(RecurrentRefineHead, "cost_parts", _concatenated_cost), \
            mock.patch("dort_plugin.models.roi_extractors.local_volume.pool_lifted_frustum", _gathered_pool), \
            mock.patch.object(ChannelsLastMaxPool2d, "forward", torch.nn.MaxPool2d.forward), \
            mock.patch("dort_plugin.datasets.transforms.formatting.uint8_channels_first", _strided_channels_first), \
            mock.patch("dort_plugin.datasets.transforms.depth.depth_map", _sorted_depth_map):
        yield


_cost_parts = RecurrentRefineHead.cost_parts


def _concatenated_cost(self, volumes, time_offsets):
    """``RecurrentRefineHead.cost_parts`` before the lever: the cost volumes concatenated, which
    RefineNet's first convolutions then read whole."""
    return _cost_parts(self, volumes, time_offsets).dense()


def _strided_splat(self, depth, context, intrinsics, ida, cam2target):
    """``LSSViewTransformer.splat`` with :func:`_strided_lift` (and the module's ``voxel_pool``, which
    :func:`levers_off` replaces too)."""
    b, n, d, h, w = depth.shape
    pts = frustum_points(intrinsics, ida, cam2target, (h, w), self.stride, self.dbound)
    lifted = _strided_lift(depth, context).reshape(b, n * d * h * w, -1)
    return lss_view_transformer.voxel_pool(pts.reshape(b, -1, 3), lifted, self.xbound, self.ybound, self.zbound)


def _gathered_sample(depth, context, view_index, coords):
    """``sample_lifted_frustum`` before ``embedding_bag``: the same corners and weights
    (:func:`frustum_corners`), but each of the four context rows gathered and weighted on its own,
    an (M, C) intermediate each."""
    rows, weight = frustum_corners(depth, view_index, coords)
    table = context.permute(0, 2, 3, 1).reshape(-1, context.shape[1])
    out = 0.0
    for k in range(4):
        out = out + weight[:, k, None] * table[rows[:, k]]
    return out


def _gathered_pool(depth, context, view_index, coords, bag, num_bags, weight):
    """``pool_lifted_frustum`` as ``LocalVolumeRoIExtractor`` used it before: every (point, camera)
    sample materialised, summed per point by ``index_add`` and divided by its number of cameras
    (``weight`` is that 1 / count)."""
    samples = _gathered_sample(depth, context, view_index, coords)
    summed = samples.new_zeros(num_bags, samples.shape[1]).index_add(0, bag, samples)
    return summed / torch.bincount(bag, minlength=num_bags).clamp(min=1).to(summed)[:, None]


def lever_micro_benchmarks(repeats: int, smoke: bool) -> None:
    """Each data / pooling lever against the code it replaced, interleaved, at the demo detector's
    sizes (one 2-frame, 6-camera 224x400 sample; its frustum of 2 x 6 x 40 x 14 x 25 points), and
    the refinement's at the demo DORT's (a batch of 2 x 50 proposals, 2 frames, 32 channels)."""
    rng = np.random.default_rng(0)
    t, n, h, w, d = (1, 1, 16, 24, 4) if smoke else (2, 6, 224, 400, 40)
    img = rng.integers(0, 256, (t, n, h, w, 3), dtype=np.uint8)
    norm = NormalizeMultiViewImages()

    def pack(x):
        return torch.from_numpy(np.ascontiguousarray(x.transpose(0, 1, 4, 2, 3)))

    points = torch.rand(2, n * d * (h // 16 or 1) * (w // 16 or 1), 3) * torch.tensor([100.0, 100.0, 10.0]) - \
        torch.tensor([50.0, 50.0, 5.0])
    feats = torch.randn(*points.shape[:2], 32, requires_grad=True)
    bounds = ((-40.0, 40.0, 1.0), (-40.0, 40.0, 1.0), (-5.0, 3.0, 8.0))

    def pool(fn):
        fn(points, feats, *bounds).sum().backward()

    depth = torch.rand(2, n, d, max(h // 16, 1), max(w // 16, 1)).softmax(2).requires_grad_()
    context = torch.randn(2, n, 32, *depth.shape[-2:], requires_grad=True)

    def lift(fn):
        fn(depth, context).reshape(2, -1, 32).sum().backward()

    head_cfg = Config.fromfile(str(REFINEMENT_BASE)).synthetic_refine_head.to_dict()
    grid = (2, 3, 3) if smoke else (8, 12, 12)
    head = MODELS.build(dict(head_cfg, in_channels=32, spatial_size=grid[1:]))
    volumes = torch.randn(4 if smoke else 100, 2, 32, *grid)
    time_offsets = torch.tensor([0.0, 0.5]).expand(volumes.shape[0], 2)

    def refine(cost_of):
        residuals, log_sigma = head.net(cost_of(volumes, time_offsets))
        (residuals.sum() + log_sigma.sum()).backward()

    stem = torch.relu(torch.randn(t * n, 16, max(h // 2, 1), max(w // 2, 1)))  # the stem's ReLU output
    nchw_pool, stem_pool = torch.nn.MaxPool2d(3, 2, 1), ChannelsLastMaxPool2d(3, 2, 1)

    def max_pool(module):
        x = stem.clone().requires_grad_()
        module(x).sum().backward()
        with torch.no_grad():  # the past frame's pass
            module(stem)

    # The depth targets of one sample: 12 images, a few thousand lidar points in each.
    uv = [np.stack([rng.uniform(0, w, 4000), rng.uniform(0, h, 4000)], 1) for _ in range(t * n)]
    z = [rng.uniform(1.0, 60.0, 4000) for _ in range(t * n)]
    s = 16 if h % 16 == 0 and w % 16 == 0 else 1

    def depth_maps(fn):
        for p, d in zip(uv, z):
            fn(p, d, h, w, s)

    cases = {"normalise + pack, one sample": (lambda: pack(_plain_normalise(norm, img)),
                                              lambda: pack(norm._normalise(img))),
             # the uint8 images of one sample made channels-first (normalised in the model)
             "pack uint8, one sample": (lambda: _strided_channels_first(img), lambda: uint8_channels_first(img)),
             "voxel pooling, forward + backward": (lambda: pool(_masked_voxel_pool), lambda: pool(voxel_pool)),
             "lift, forward + backward": (lambda: lift(_strided_lift), lambda: lift(lift_frustum)),
             # RefineNet on the concatenated cost volumes against their parts (cost_volume.py)
             "RefineNet, forward + backward": (lambda: refine(head.cost_volumes), lambda: refine(head.cost_parts)),
             # the stem's max pool, 12 images: one frame with gradients, one without
             "stem max pool, 2 frames": (lambda: max_pool(nchw_pool), lambda: max_pool(stem_pool)),
             "depth targets' map, one sample": (lambda: depth_maps(_sorted_depth_map), lambda: depth_maps(depth_map))}
    print(f"{'lever':<36} {'before ms':>9} {'after ms':>8} {'speed-up':>8}")
    for name, (before, after) in cases.items():
        times = {before: [], after: []}
        for _ in range(repeats):
            for fn in (before, after):
                start = time.perf_counter()
                fn()
                times[fn].append(time.perf_counter() - start)
        b, a = _median(times[before]), _median(times[after])
        print(f"{name:<36} {1e3 * b:>9.1f} {1e3 * a:>8.1f} {b / a:>7.2f}x")
    b, a = batch_transfer_seconds(repeats, smoke)
    print(f"{'receive a worker batch, 2 samples':<36} {1e3 * b:>9.1f} {1e3 * a:>8.1f} {b / a:>7.2f}x")


class _HeldBatch(torch.utils.data.Dataset):
    """One BEVDepth 2-frame sample's tensors, as ``PackDetInputs`` gives them, whatever the index."""

    def __init__(self, t, n, h, w):
        self.shapes = dict(intrinsics=(t, n, 3, 3), ida=(t, n, 3, 3), cam2ref=(t, n, 4, 4), ref2cur=(t, 4, 4),
                           bda=(4, 4), time_offsets=(t,), depth_gt=(1, n, max(h // 16, 1), max(w // 16, 1)))
        self.img = torch.zeros(t, n, 3, h, w, dtype=torch.uint8)

    def __len__(self):
        return 10 ** 6

    def __getitem__(self, i):
        sample = {k: torch.zeros(v) for k, v in self.shapes.items()}
        return dict(sample, img=self.img, frame_valid=torch.ones(self.img.shape[0], dtype=torch.bool),
                    gt_boxes=torch.zeros(30, 9), gt_labels=torch.zeros(30, dtype=torch.long), metas={})


def batch_transfer_seconds(repeats: int, smoke: bool) -> tuple:
    """Median seconds the training process takes to receive a ready batch from a warm worker:
    every tensor in shared memory (before) against :class:`WorkerCollate`'s small ones by value."""
    dataset = _HeldBatch(*((1, 1, 16, 24) if smoke else (2, 6, 224, 400)))
    loaders = {kind: iter(torch.utils.data.DataLoader(dataset, batch_size=2, num_workers=1, collate_fn=fn))
               for kind, fn in (("before", collate), ("after", WorkerCollate(collate)))}
    times = {kind: [] for kind in loaders}
    for it in loaders.values():
        next(it)
    for _ in range(max(repeats, 3)):
        for kind, it in loaders.items():
            time.sleep(0.1)  # the worker has the next batch ready
            start = time.perf_counter()
            next(it)
            times[kind].append(time.perf_counter() - start)
    return _median(times["before"]), _median(times["after"])


def print_table(rows: dict, args) -> None:
    """The table of :func:`measure` rows (printed after each row, so a long run shows its progress)."""
    print(f"\nthreads: torch {torch.get_num_threads()}; repeats {args.repeats} x {args.steps} steps; "
          f"GEMM {args.gemm_size}^3 in the row's precision (fp32; bf16 for the [bf16 autocast] rows)")
    head = (f"{'config':<40} {'GFLOP':>7} {'compute s':>9} {'GFLOP/s':>8} {'GEMM GFLOP/s':>12} {'of GEMM':>7} "
            f"{'iter s':>7} {'data lost':>9} {'wait s':>7} {'loader s':>8}")
    print(head)
    print("-" * len(head))
    for label, r in rows.items():
        rate = r["gflop"] / r["compute"]
        lost = max(0.0, 1.0 - r["compute"] / r["iter"])
        print(f"{label:<40} {r['gflop']:>7.1f} {r['compute']:>9.3f} {rate:>8.1f} {r['gemm']:>12.1f} "
              f"{rate / r['gemm']:>7.2f} {r['iter']:>7.3f} {lost:>9.1%} {r['wait']:>7.3f} {r['loader']:>8.3f}")
    print("\nGFLOP: one step, forward + backward (torch's counter: matmuls and convolutions, multiply-add = 2)")
    print("iter s: a training iteration fed by the config's loader; data lost = 1 - compute / iter;")
    print("wait s: the part of iter s spent waiting for the batch;")
    print("loader s: one batch from the loader alone. Ratios are what to compare across machines.")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--configs", nargs="+", choices=sorted(CONFIGS), default=list(CONFIGS))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=3, help="steps per repeat and kind of timing")
    parser.add_argument("--gemm-size", type=int, default=2048)
    parser.add_argument("--root", type=Path, help="an existing synthetic dataset (default: generate one)")
    parser.add_argument("--scenes", type=int, default=4)
    parser.add_argument("--detector-checkpoint", type=Path, help="DORT's detector (default: untrained)")
    parser.add_argument("--baseline", action="store_true", help="add rows with the levers switched off")
    parser.add_argument("--amp", action="store_true",
                        help="add rows trained under optim_wrapper.amp=True (bfloat16 autocast on the CPU)")
    parser.add_argument("--levers", action="store_true",
                        help="only the levers' micro-benchmarks (each against the code it replaced)")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes, to check that it runs")
    args = parser.parse_args(argv)
    if args.smoke:
        args.repeats, args.steps, args.gemm_size, args.scenes = 1, 1, 256, 2
        args.amp = True  # so that the autocast rows keep running too
    if args.levers or args.smoke:
        lever_micro_benchmarks(args.repeats, args.smoke)
        if args.levers:
            return
    torch.manual_seed(0)
    with contextlib.ExitStack() as stack:
        work = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="bench_train_step_")))
        root = args.root
        if root is None:
            from dort_plugin.datasets.synthetic import generate_synthetic_dataset
            root = generate_synthetic_dataset(
                work / "synthetic", num_scenes=args.scenes, samples_per_scene=3 if args.smoke else 10,
                image_size=SMOKE_IMAGE if args.smoke else (400, 224), version=demo.VERSION, progress=False)
        root = demo.ensure_dataset(root)
        rows = {}
        for name in args.configs:
            # A config's rows ([levers off], [bf16 autocast]) alternate repeat by repeat, so that the
            # machine's slow speed swings (20-30 % here) fall on all of them alike.
            measurements = {}
            variants = [(False, False)] + [(True, False)] * args.baseline + [(False, True)] * args.amp
            for baseline, amp in variants:
                label = name + (" [levers off]" if baseline else "") + (" [bf16 autocast]" if amp else "")
                with levers_off(baseline):
                    cfg = build_config(name, root, work / label.replace(" ", "_"), args.smoke,
                                       args.detector_checkpoint, baseline)
                    if amp:
                        cfg.optim_wrapper.amp = True
                    measurements[label] = (baseline, Measurement(Trainer(cfg, work / label.replace(" ", "_") / "run")))
            for _ in range(args.repeats):
                for baseline, measurement in measurements.values():
                    with levers_off(baseline):  # a worker forked in this round gets the same code
                        measurement.round(args.steps, args.gemm_size)
            rows.update({label: m.row() for label, (_, m) in measurements.items()})
            print_table(rows, args)


if __name__ == "__main__":
    main()
