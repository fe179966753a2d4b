"""DORT's motion ablation on the synthetic val set (issue 5; the paper's Table 5).

Trains the BEVDepth-style proposal detector once, then DORT around it (frozen) with
``motion='static'``, ``'pred'`` and ``'gt'``, each for the same budget, and prints one table:
mAP, mATE, mAVE, NDS, AMOTA and mATE over moving objects only. ``gt`` uses the matched ground-truth
velocity to warp past frames (an upper bound), so its test pipeline loads annotations.

    python benchmarks/bench_dort_motion.py --detector-minutes 6 --dort-minutes 3

``--cfg-options KEY=VALUE ...`` changes every DORT config (e.g.
``model.refine_head.loss_refine.beta=0.0``), for ablations of the refinement around one detector.
"""
from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

from dort_plugin import demo
from registry import CfgOptionsAction


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="data/synthetic")
    parser.add_argument("--work-dir", default="work_dirs/bench_dort_motion")
    parser.add_argument("--detector-minutes", type=float, default=6.0)
    parser.add_argument("--dort-minutes", type=float, default=3.0)
    parser.add_argument("--motions", nargs="+", default=["static", "pred", "gt"])
    parser.add_argument("--detector-checkpoint", help="reuse a trained detector instead of training one")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cfg-options", nargs="+", action=CfgOptionsAction, default={},
                        help="KEY=VALUE overrides of every DORT config")
    args = parser.parse_args()

    start = time.time()
    root = demo.ensure_dataset(args.root)
    work = Path(args.work_dir)
    det_cfg = demo.detector_config(root, work / "detector", args.detector_minutes)
    det_ckpt = args.detector_checkpoint
    if not det_ckpt:
        det_ckpt = demo.train_stage(det_cfg, args.seed, progress=False)
        shutil.rmtree(demo.detector_cache_dir(det_ckpt), ignore_errors=True)  # outputs of an older detector
    rows = {"proposal detector": demo.evaluate_stage(det_cfg, det_ckpt, work / "detector", progress=False)["row"]}
    for motion in args.motions:
        cfg = demo.dort_config(det_cfg, det_ckpt, motion, work / f"dort_{motion}", args.dort_minutes)
        cfg.merge_from_dict(args.cfg_options)
        if motion == "gt":  # the ground-truth velocity is looked up at test time too
            pipeline = cfg.test_dataloader.dataset.pipeline
            pipeline.insert(1, dict(type="LoadAnnotations3D", classes=cfg.get("class_names")))
        ckpt = demo.train_stage(cfg, args.seed, progress=False)
        rows[f"DORT ({motion} motion)"] = demo.evaluate_stage(cfg, ckpt, work / f"dort_{motion}", progress=False)["row"]
    print(demo.format_table(rows))
    detector = f"reused {args.detector_checkpoint}" if args.detector_checkpoint else f"{args.detector_minutes} min"
    print(f"budgets: detector {detector}, each DORT {args.dort_minutes} min; "
          f"total wall time {(time.time() - start) / 60:.1f} min")
    (work / "table.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
