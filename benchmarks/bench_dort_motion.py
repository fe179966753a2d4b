"""DORT's motion ablation on the synthetic val set (issue 5; the paper's Table 5).

Trains the BEVDepth-style proposal detector once, then DORT around it (frozen) with
``motion='static'``, ``'pred'`` and ``'gt'``, each for the same budget, and prints one table:
mAP, mATE, mAVE, NDS, AMOTA and mATE over moving objects only. ``gt`` uses the matched ground-truth
velocity to warp past frames (an upper bound), so its test pipeline loads annotations.

    python benchmarks/bench_dort_motion.py [--detector-iters 360] [--dort-iters 300]

The stages train iteration counts (the demo's by default), so a seed fixes the table;
``--detector-minutes`` / ``--dort-minutes`` train for wall-clock budgets instead. ``--smoke`` runs
every stage for 2 iterations on a tiny generated dataset in a temporary directory (its table means
nothing; it keeps the script running).

``--cfg-options KEY=VALUE ...`` changes every DORT config (e.g.
``model.refine_head.loss_refine.beta=0.0``), for ablations of the refinement around one detector.
"""
from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from dort_plugin import demo
from registry import CfgOptionsAction


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="data/synthetic")
    parser.add_argument("--work-dir", default="work_dirs/bench_dort_motion")
    parser.add_argument("--detector-iters", type=int, default=demo.DETECTOR_ITERS)
    parser.add_argument("--dort-iters", type=int, default=demo.DORT_ITERS)
    parser.add_argument("--detector-minutes", type=float, help="a wall-clock budget instead of --detector-iters")
    parser.add_argument("--dort-minutes", type=float, help="a wall-clock budget instead of --dort-iters")
    parser.add_argument("--motions", nargs="+", default=["static", "pred", "gt"])
    parser.add_argument("--detector-checkpoint", help="reuse a trained detector instead of training one")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cfg-options", nargs="+", action=CfgOptionsAction, default={},
                        help="KEY=VALUE overrides of every DORT config")
    parser.add_argument("--smoke", action="store_true", help="2 iterations per stage on a tiny dataset")
    args = parser.parse_args(argv)
    if args.smoke:
        with tempfile.TemporaryDirectory() as tmp:
            return run(args, Path(tmp) / "data", Path(tmp) / "work", dict(scenes=2, samples_per_scene=3), 2, 2)
    return run(args, args.root, Path(args.work_dir), {}, args.detector_iters, args.dort_iters)


def run(args, root, work: Path, dataset_size: dict, detector_iters: int, dort_iters: int) -> None:
    start = time.time()
    root = demo.ensure_dataset(root, **dataset_size)
    det_iters = None if args.detector_minutes else detector_iters
    det_cfg = demo.detector_config(root, work / "detector", det_iters, args.detector_minutes)
    det_ckpt = args.detector_checkpoint
    if not det_ckpt:
        det_ckpt = demo.train_stage(det_cfg, args.seed, progress=False)
        shutil.rmtree(demo.detector_cache_dir(det_ckpt), ignore_errors=True)  # outputs of an older detector
    rows = {"proposal detector": demo.evaluate_stage(det_cfg, det_ckpt, work / "detector", progress=False)["row"]}
    for motion in args.motions:
        cfg = demo.dort_config(det_cfg, det_ckpt, motion, work / f"dort_{motion}",
                               None if args.dort_minutes else dort_iters, args.dort_minutes)
        cfg.merge_from_dict(args.cfg_options)
        if motion == "gt":  # the ground-truth velocity is looked up at test time too
            pipeline = cfg.test_dataloader.dataset.pipeline
            pipeline.insert(1, dict(type="LoadAnnotations3D", classes=cfg.get("class_names")))
        ckpt = demo.train_stage(cfg, args.seed, progress=False)
        rows[f"DORT ({motion} motion)"] = demo.evaluate_stage(cfg, ckpt, work / f"dort_{motion}", progress=False)["row"]
    print(demo.format_table(rows))
    detector = (f"reused {args.detector_checkpoint}" if args.detector_checkpoint else
                f"{args.detector_minutes} min" if args.detector_minutes else f"{det_iters} iterations")
    each = f"{args.dort_minutes} min" if args.dort_minutes else f"{dort_iters} iterations"
    print(f"schedules: detector {detector}, each DORT {each}; total wall time {(time.time() - start) / 60:.1f} min")
    (work / "table.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
