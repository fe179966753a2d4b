"""Do the proposal detectors learn? Train each on the synthetic data for a fixed schedule.

For each detector config (BEVDepth-style and PGD-style, synthetic CPU configs) it evaluates the
untrained model on the val split, trains ``--iters`` iterations (default 360, the demo's detector
schedule: a seed fixes the result) or, when asked, for ``--minutes`` of wall clock instead (the
result then depends on the machine's load), with the configs' own warm-up and learning rates,
evaluates again, and prints one table: mAP, mATE, NDS, car AP, iterations and wall time, before
and after. The figures also go to a JSON file (``--out``). Needs the synthetic dataset with cached
infos (``--root``, default the configs' ``data/synthetic``)::

    dort synth --out data/synthetic --scenes 10 --seed 0
    dort create-infos --root data/synthetic --version v1.0-trainval
    OMP_NUM_THREADS=2 python benchmarks/bench_detector_learning.py [--iters 360 | --minutes 5] \\
        [--detectors bevdepth pgd] [--out work_dirs/bench_detector_learning.json] \\
        [--cfg-options KEY=VALUE ...]

Run one detector at a time on a small machine: training uses every core it is given.

``--smoke`` generates a dataset of 2 scenes x 3 samples in a temporary directory and trains each
detector 2 iterations there, so the test suite keeps the benchmark running; its figures mean nothing.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dort_plugin import demo  # noqa: E402
from dort_plugin.engine.runner import Runner  # noqa: E402
from registry import CfgOptionsAction, Config  # noqa: E402

CONFIGS = {
    "bevdepth": "configs/bevdepth/bevdepth_r18_synthetic.py",
    "pgd": "configs/pgd/pgd_r18_synthetic.py",
}
COLUMNS = ("mAP", "mATE", "NDS", "AP/car")


def evaluate(runner: Runner) -> dict:
    """The val metrics of the runner's current model, plus the inference wall time."""
    start = time.time()
    metrics = runner.test(runner.cfg["val_dataloader"], runner.cfg["val_evaluator"])
    return {**{k: float(metrics[k]) for k in COLUMNS}, "eval_s": time.time() - start}


def run_detector(name: str, iters: int | None, minutes: float | None, work_dir: Path, cfg_options: dict,
                 seed: int, root: str | None = None) -> dict:
    """Untrained and trained val metrics of one detector, trained ``iters`` iterations (or, when
    ``iters`` is None, for ``minutes`` of wall clock) on the dataset at ``root`` (default: the config's)."""
    cfg = Config.fromfile(str(ROOT / CONFIGS[name]))
    if root is not None:
        demo._set_root(cfg, root)
    if cfg_options:
        cfg.merge_from_dict(cfg_options)
    cfg.merge_from_dict(demo.schedule_options(iters, minutes))
    runner = Runner(cfg, work_dir=work_dir / name, seed=seed, device="cpu", progress=False)
    before = evaluate(runner)
    start = time.time()
    runner.train()
    train_s = time.time() - start
    after = evaluate(runner)
    return {"config": CONFIGS[name], "max_iters": iters, "minutes": minutes, "iterations": runner.iter,
            "batch_size": cfg["train_dataloader"]["batch_size"], "train_s": train_s,
            "threads": torch.get_num_threads(), "untrained": before, "trained": after}


def format_table(results: dict) -> str:
    head = f"{'detector':<10} {'model':<10} " + " ".join(f"{c:>7}" for c in COLUMNS) + \
        f" {'iters':>6} {'train s':>8} {'eval s':>7}"
    lines = [head, "-" * len(head)]
    for name, r in results.items():
        for state in ("untrained", "trained"):
            m = r[state]
            iters, train_s = (r["iterations"], f"{r['train_s']:.0f}") if state == "trained" else (0, "-")
            lines.append(f"{name:<10} {state:<10} " + " ".join(f"{m[c]:7.3f}" for c in COLUMNS) +
                         f" {iters:>6} {train_s:>8} {m['eval_s']:7.0f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    schedule = parser.add_mutually_exclusive_group()
    schedule.add_argument("--iters", type=int, default=demo.DETECTOR_ITERS,
                          help="training iterations per detector (default: the demo's detector schedule)")
    schedule.add_argument("--minutes", type=float,
                          help="train for this wall-clock budget per detector instead of --iters")
    parser.add_argument("--detectors", nargs="+", choices=sorted(CONFIGS), default=list(CONFIGS))
    parser.add_argument("--work-dir", default="work_dirs/bench_detector_learning",
                        help="checkpoints and logs, one sub-folder per detector")
    parser.add_argument("--out", default="work_dirs/bench_detector_learning.json", help="JSON of the figures")
    parser.add_argument("--root", help="dataset root (default: the configs' data_root)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cfg-options", nargs="+", action=CfgOptionsAction, default={}, metavar="KEY=VALUE",
                        help="override entries of every detector's config (for tuning probes)")
    parser.add_argument("--smoke", action="store_true",
                        help="2 iterations on a tiny generated dataset, to check that it runs")
    args = parser.parse_args(argv)
    iters = None if args.minutes is not None else args.iters
    with tempfile.TemporaryDirectory() as tmp:
        if args.smoke:
            args.root = str(demo.ensure_dataset(Path(tmp) / "data", scenes=2, samples_per_scene=3))
            iters, args.minutes = 2, None
            args.work_dir, args.out = str(Path(tmp) / "work"), str(Path(tmp) / "figures.json")
        return run_all(args, iters)


def run_all(args, iters: int | None) -> int:
    """Trains and evaluates every detector of ``args``, prints the table and writes the JSON."""
    results = {}
    for name in args.detectors:
        results[name] = run_detector(name, iters, args.minutes, Path(args.work_dir), args.cfg_options, args.seed,
                                     args.root)
        print(format_table({name: results[name]}), flush=True)  # each as it finishes
    if len(results) > 1:
        print(format_table(results))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"cfg_options": args.cfg_options, "results": results}, indent=2))
    print(f"figures written to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
