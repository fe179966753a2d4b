"""The paper's r50 configs on one accelerator: training speed, memory, inference latency.

On synthetic data generated at the network's 256x704 input (so no resize is needed and no real
nuScenes is required) it reports, for ``configs/bevdepth/bevdepth_r50_2key_nuscenes.py`` and
``configs/dort/dort_bevdepth_r50_nuscenes_1f.py``:

* training iterations/s of BEVDepth fed by its own loader (its batch size and ``num_workers``; the
  inverse of the median iteration) and the peak memory of those iterations;
* inference latency (batch 1) of BEVDepth, and of DORT refining 30 and 100 objects (the detector
  included; the objects are placed by the benchmark so their number is exact);
* the voxel-pooling time (``LSSViewTransformer.splat``: lift and pool one frame of six cameras).

Times are medians of ``--repeats`` after a warm-up, with the device synchronised around each.
The ResNet-50 starts from random weights (no ImageNet file needed: speed does not depend on it).
``--dry-run`` (or ``--smoke``) runs the same code on the CPU at tiny sizes (the synthetic r18
configs, 112x192 images, 2 and 3 objects) so that the test suite keeps it working; its figures
mean nothing.

    python benchmarks/gpu_check.py [--repeats 10] [--dry-run]

``benchmarks/gpu_check.sh`` runs the model tests on the device first, then this.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the sibling benchmark's helpers
from bench_train_step import REPO, SMOKE_IMAGE, Trainer, smoke_sizes  # noqa: E402

from dort_plugin import demo  # noqa: E402
from dort_plugin.engine.runner import move_to_device  # noqa: E402
from registry import Config  # noqa: E402

PAPER = dict(detector=REPO / "configs" / "bevdepth" / "bevdepth_r50_2key_nuscenes.py",
             dort=REPO / "configs" / "dort" / "dort_bevdepth_r50_nuscenes_1f.py", image=(704, 256),
             objects=(30, 100), batch_size=None)
DRY_RUN = dict(detector=REPO / "configs" / "bevdepth" / "bevdepth_r18_2key_synthetic.py",
               dort=REPO / "configs" / "dort" / "dort_bevdepth_r18_synthetic.py", image=SMOKE_IMAGE,
               objects=(2, 3), batch_size=1)


def synchronize(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn, device: torch.device, repeats: int) -> float:
    """Median seconds of ``fn()`` after one warm-up call, the device synchronised around each."""
    fn()
    times = []
    for _ in range(repeats):
        synchronize(device)
        start = time.perf_counter()
        fn()
        synchronize(device)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def on_synthetic(cfg: Config, root: Path, dry_run: bool, batch_size) -> Config:
    """``cfg`` reading the synthetic dataset at ``root``, whose images already have the network's
    size: no random rescale, and no pretrained file for the image backbone."""
    demo._set_root(cfg, root)
    for key in ("train_dataloader", "val_dataloader", "test_dataloader"):
        if key not in cfg:
            continue
        cfg[key]["dataset"]["version"] = demo.VERSION
        for t in cfg[key]["dataset"]["pipeline"]:
            if t["type"] == "ImageAug3D":
                t["resize_lim"], t["bot_pct_lim"] = (1.0, 1.0), (0.0, 0.0)
    if batch_size:
        cfg.train_dataloader.batch_size = batch_size
    model = cfg.model.get("proposal_detector", cfg.model)
    model["img_backbone"]["init_cfg"] = None
    if dry_run:
        smoke_sizes(cfg)
    return cfg


def fixed_proposals(model, num_objects: int) -> None:
    """Makes DORT refine exactly ``num_objects`` boxes per sample: car-sized boxes on a ring."""
    def proposals(batch, feats, training):
        device = batch["intrinsics"].device
        angle = torch.linspace(0, 2 * torch.pi, num_objects + 1, device=device)[:-1]
        boxes = torch.zeros(num_objects, 9, device=device)
        boxes[:, 0], boxes[:, 1] = 20 * torch.cos(angle), 20 * torch.sin(angle)
        boxes[:, 2:6] = torch.tensor([0.8, 4.5, 1.9, 1.6], device=device)
        boxes[:, 7] = 5.0
        return [dict(boxes=boxes.clone(), scores=torch.linspace(1, 0.5, num_objects, device=device),
                     labels=torch.zeros(num_objects, dtype=torch.long, device=device))
                for _ in batch["metas"]]
    model.get_proposals = proposals
    model.max_proposals = num_objects


def detector_rows(rows: list, det_cfg: Config, work: Path, device: torch.device, args) -> dict:
    """BEVDepth's training speed and peak memory, inference latency and voxel-pooling time;
    returns the batch-1 test batch (on ``device``) that DORT is timed on."""
    trainer = Trainer(det_cfg, work)
    trainer.runner.device = device
    trainer.model.to(device)
    trainer.step(trainer.next_batch())  # warm-up
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    times = []
    for _ in range(args.train_iters):
        synchronize(device)
        start = time.perf_counter()
        trainer.step(trainer.next_batch())
        synchronize(device)
        if not trainer.restarted:  # a new epoch starts new loader workers: not a training cost
            times.append(time.perf_counter() - start)
    rate = 1.0 / statistics.median(times) if times else float("nan")
    peak = torch.cuda.max_memory_allocated(device) / 2 ** 30 if device.type == "cuda" else float("nan")
    rows.append((f"BEVDepth training, batch {det_cfg.train_dataloader.batch_size}", f"{rate:.2f} it/s",
                 f"peak memory {peak:.1f} GiB"))

    detector = trainer.model.eval()
    loader = trainer.runner.build_dataloader(det_cfg.test_dataloader, train=False)
    batch = move_to_device(next(iter(loader)), device)
    with torch.no_grad():
        latency = timed(lambda: detector.predict(batch), device, args.repeats)
        rows.append(("BEVDepth inference, batch 1", f"{1e3 * latency:.1f} ms", ""))
        fr = detector.extract_feat(batch)["frustum"]
        vt = detector.view_transformer
        pool = timed(lambda: vt.splat(fr["depth"][:, 0], fr["context"][:, 0], batch["intrinsics"][:, 0],
                                      batch["ida"][:, 0], batch["cam2ref"][:, 0]), device, args.repeats)
    d, h, w = fr["depth"].shape[3:]
    rows.append(("voxel pooling (one frame, 6 cameras)", f"{1e3 * pool:.1f} ms", f"{d} bins x {h}x{w} cells"))
    return batch


def dort_rows(rows: list, dort_cfg: Config, batch: dict, objects, device: torch.device, repeats: int) -> None:
    """DORT's inference latency (detector included) refining each number of ``objects``."""
    from dort_plugin.registry import MODELS
    dort = MODELS.build(dort_cfg.model.to_dict()).to(device).eval()
    with torch.no_grad():
        for n in objects:
            fixed_proposals(dort, n)
            latency = timed(lambda: dort.predict(batch), device, repeats)
            rows.append((f"DORT inference, {n} objects", f"{1e3 * latency:.1f} ms", f"{dort.num_iters} iterations"))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--train-iters", type=int, default=20)
    parser.add_argument("--dry-run", "--smoke", action="store_true", help="CPU, tiny sizes: check that it runs")
    args = parser.parse_args(argv)
    setting = DRY_RUN if args.dry_run else PAPER
    if args.dry_run:
        args.repeats, args.train_iters = 1, 2
    device = torch.device("cpu" if args.dry_run or not torch.cuda.is_available() else "cuda")
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU"
    sizes = "dry run, tiny sizes" if args.dry_run else "r50, 256x704"
    print(f"device: {name}; torch {torch.__version__}; {sizes}")
    torch.manual_seed(0)
    rows = []
    with tempfile.TemporaryDirectory(prefix="gpu_check_") as tmp:
        from dort_plugin.datasets.synthetic import generate_synthetic_dataset
        root = generate_synthetic_dataset(Path(tmp) / "synthetic", num_scenes=2 if args.dry_run else 5,
                                          samples_per_scene=3 if args.dry_run else 8,
                                          image_size=setting["image"], version=demo.VERSION, progress=False)
        root = demo.ensure_dataset(root)

        det_cfg = on_synthetic(Config.fromfile(str(setting["detector"])), root, args.dry_run, setting["batch_size"])
        batch = detector_rows(rows, det_cfg, Path(tmp) / "train", device, args)
        dort_cfg = on_synthetic(Config.fromfile(str(setting["dort"])), root, args.dry_run, setting["batch_size"])
        dort_rows(rows, dort_cfg, batch, setting["objects"], device, args.repeats)
    width = max(len(r[0]) for r in rows)
    for label, value, note in rows:
        print(f"{label:<{width}}  {value:>12}  {note}")


if __name__ == "__main__":
    main()
