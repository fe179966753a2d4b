"""Cost of DORT's object-wise refinement vs the global BEV stage it replaces (paper Sec. 4.2).

Both sides start from the same 2.5D frustum of one frame: six 256x704 cameras at stride 16
(16x44 cells), 112 depth bins (2-58 m at 0.5 m) and 80 context channels, the paper's BEVDepth-R50
setting (configs/_base_/models/bevdepth_r50.py). The image trunk and the depth net that produce it
are shared and not counted.

* local: one local-volume pass for N objects: ``LocalVolumeRoIExtractor`` with the paper's grid
  (0.8 m cells over [-5, 5] x [-5, 5] x [-2, 4] m) samples the frustum, and one iteration of
  ``RecurrentRefineHead`` (RefineNet: blocks 256, 256, 256, 64, 64, 64, the MLP, the fused update)
  refines the boxes. DORT runs this ``num_iters x frames`` times per sample (3 x 2 in the 1-past-frame
  configs: the sampling and RefineNet scale with both).
* global: the BEVDepth-style BEV stage at the same 0.8 m cells: voxel pooling of the lifted frustum
  into the 128x128 grid over +-51.2 m, then the BEV encoder (ResNet-18-style backbone + SECONDFPN);
  the detection head is not counted.

FLOPs come from ``torch.utils.flop_counter.FlopCounterMode``, which counts matrix products and
convolutions (a multiply-add = 2 FLOPs; mmcv-style counters, as papers often use, count it once);
gathers, scatters and element-wise work (the frustum sampling, the voxel pooling) count zero there
and show up in the CPU time only. CPU time: median of ``--repeats`` runs after a warm-up, on
``OMP_NUM_THREADS`` threads (default 1). The paper reports 25.2 vs 74.4 GFLOPs for one
local-volume pass vs the global BEV.

    OMP_NUM_THREADS=1 python benchmarks/bench_dort_cost.py [--objects 10 30 100] [--repeats 3]

``--smoke`` runs the same code on a tiny rig (one 64x176 camera, 2 objects, one repeat) so the test
suite keeps the benchmark running; its figures mean nothing.
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

import dort_plugin.models  # noqa: E402,F401  (registers the components)
from dort_plugin.registry import MODELS  # noqa: E402
from registry import Config  # noqa: E402

PAPER_GFLOPS = {"local": 25.2, "global": 74.4}
BEVDEPTH_R50 = Path(__file__).resolve().parents[1] / "configs" / "_base_" / "models" / "bevdepth_r50.py"
NUM_CAMS, IMG_H, IMG_W = 6, 256, 704


def camera_ring(num_cams: int = NUM_CAMS, img_h: int = IMG_H, img_w: int = IMG_W):
    """nuScenes-like rig: ``K`` of a 900x1600 camera, BEVDepth's test ``ida`` (resize 0.44, bottom
    crop to 256x704), cameras 1.5 m high looking outwards at equal yaw steps.

    Returns:
        intrinsics (1, N, 3, 3), ida (1, N, 3, 3), cam2ref (1, N, 4, 4).
    """
    k = torch.tensor([[1266.0, 0.0, 800.0], [0.0, 1266.0, 450.0], [0.0, 0.0, 1.0]])
    ida = torch.tensor([[0.44, 0.0, -(1600 * 0.44 - img_w) / 2], [0.0, 0.44, -(900 * 0.44 - img_h)],
                        [0.0, 0.0, 1.0]])
    axes = torch.tensor([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # OpenCV -> ego, yaw 0
    cams = []
    for i in range(num_cams):
        a = 2 * math.pi * i / num_cams
        rz = torch.tensor([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0],
                           [0.0, 0.0, 1.0]])
        t = torch.eye(4)
        t[:3, :3] = rz @ axes
        t[:3, 3] = torch.tensor([math.cos(a), math.sin(a), 1.5])
        cams.append(t)
    return k.expand(1, num_cams, 3, 3), ida.expand(1, num_cams, 3, 3), torch.stack(cams)[None]


def random_boxes(n: int, gen: torch.Generator) -> torch.Tensor:
    """(n, 9) car-sized boxes within 45 m, moving at up to 10 m/s."""
    boxes = torch.zeros(n, 9)
    boxes[:, :2] = (torch.rand(n, 2, generator=gen) * 2 - 1) * 45.0
    boxes[:, 2] = 0.8
    boxes[:, 3:6] = torch.tensor([4.5, 1.9, 1.6])
    boxes[:, 6] = (torch.rand(n, generator=gen) * 2 - 1) * math.pi
    boxes[:, 7:9] = (torch.rand(n, 2, generator=gen) * 2 - 1) * 10.0
    return boxes


def measure(fn, repeats: int) -> tuple[float, float]:
    """(GFLOPs counted by torch, median CPU milliseconds) of ``fn()``."""
    with torch.no_grad():
        counter = FlopCounterMode(display=False)
        with counter:
            fn()
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
    return counter.get_total_flops() / 1e9, 1e3 * statistics.median(times)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--objects", type=int, nargs="+", default=[10, 30, 100])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--smoke", action="store_true", help="tiny sizes, to check that it runs")
    args = parser.parse_args(argv)
    num_cams, img_h, img_w = (1, 64, 176) if args.smoke else (NUM_CAMS, IMG_H, IMG_W)
    if args.smoke:
        args.objects, args.repeats = [2], 1
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)

    bev_cfg = Config.fromfile(str(BEVDEPTH_R50))
    m = bev_cfg.model.to_dict()
    view_transformer = MODELS.build(m["view_transformer"]).eval()
    bev_backbone, bev_neck = MODELS.build(m["bev_backbone"]).eval(), MODELS.build(m["bev_neck"]).eval()
    extractor = MODELS.build(dict(type="LocalVolumeRoIExtractor", xy_range=(-5.0, 5.0),
                                  z_range=(-2.0, 4.0), cell_size=0.8)).eval()
    channels = view_transformer.context_channels
    # spatial_size: RefineNet flattens its (Y, X) map (DORT fills this in from its extractor)
    head = MODELS.build(dict(type="RecurrentRefineHead", in_channels=channels,
                             block_channels=(256, 256, 256, 64, 64, 64),
                             spatial_size=extractor.grid_shape[1:])).eval()

    intrinsics, ida, cam2ref = camera_ring(num_cams, img_h, img_w)
    d, h, w = view_transformer.num_bins, img_h // view_transformer.stride, img_w // view_transformer.stride
    depth = torch.randn(1, num_cams, d, h, w, generator=gen).softmax(dim=2)
    context = torch.randn(1, num_cams, channels, h, w, generator=gen)
    batch = dict(intrinsics=intrinsics[:, None], ida=ida[:, None], cam2ref=cam2ref[:, None],
                 ref2cur=torch.eye(4)[None, None], time_offsets=torch.zeros(1, 1))
    frustum = dict(depth=depth[:, None], context=context[:, None])

    def global_bev():
        bev = view_transformer.splat(depth, context, intrinsics, ida, cam2ref)
        return bev_neck([bev] + list(bev_backbone(bev)))

    g_flops, g_ms = measure(global_bev, args.repeats)
    pool_ms = measure(lambda: view_transformer.splat(depth, context, intrinsics, ida, cam2ref), args.repeats)[1]
    ny, nx = view_transformer.bev_shape
    print(f"frustum: {num_cams} cameras x {d} bins x {h}x{w} cells x {channels} channels (one frame); "
          f"threads: {torch.get_num_threads()}")
    print(f"local volume: {extractor.grid_shape} (Z, Y, X) cells per object; global BEV: {ny}x{nx} cells")
    print()
    print(f"{'objects':>7} | {'local GFLOPs':>12} {'local ms':>9} {'(sampling)':>10} | {'global GFLOPs':>13} "
          f"{'global ms':>9} {'(pooling)':>9} | {'FLOPs local/global':>18} {'time local/global':>17}")
    print("-" * 122)
    for n in args.objects:
        boxes = random_boxes(n, gen)
        batch_idx = torch.zeros(n, dtype=torch.long)
        valid = torch.ones(n, 1, dtype=torch.bool)

        def extract(b):
            return extractor(b, batch_idx, frustum, batch, view_transformer.dbound, view_transformer.stride)[0]

        l_flops, l_ms = measure(lambda: head(boxes, extract, torch.zeros(n, 1), valid, num_iters=1),
                                args.repeats)
        sample_ms = measure(lambda: extract(boxes), args.repeats)[1]
        print(f"{n:>7} | {l_flops:>12.1f} {l_ms:>9.0f} {sample_ms:>10.0f} | {g_flops:>13.1f} {g_ms:>9.0f} "
              f"{pool_ms:>9.0f} | {l_flops / g_flops:>18.2f} {l_ms / g_ms:>17.2f}")
    print()
    print("local  = LocalVolumeRoIExtractor (frustum sampling) + one RecurrentRefineHead iteration "
          "(RefineNet 256->64, MLP, fusion) for N objects, one frame; (sampling) = the extractor alone")
    print("global = voxel pooling into the +-51.2 m / 0.8 m BEV grid + BEV encoder (ResNet-18-style + "
          "SECONDFPN), no head; (pooling) = the voxel pooling alone")
    print("DORT repeats the local pass num_iters x frames times per sample (3 x 2 with 1 past frame)")
    print("FLOPs: torch's counter, matmuls and convolutions only (multiply-add = 2); sampling and "
          "pooling count zero there and show in the CPU time")
    print(f"paper: {PAPER_GFLOPS['local']} GFLOPs (one local-volume pass) vs {PAPER_GFLOPS['global']} "
          "GFLOPs (global BEV)")


if __name__ == "__main__":
    main()
