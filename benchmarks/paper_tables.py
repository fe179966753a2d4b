"""The DORT paper's tables, measured like the paper on the synthetic data (known truth, 3+ seeds).

One command, resumable: every finished stage (a detector trained, a DORT variant trained for one
seed, one evaluation) leaves its result in ``--work-dir``, and a rerun skips it.

1. Each proposal detector (the BEVDepth-style 2-keyframe model of the demo, the PGD-style model)
   is trained once for ``--detector-iters`` iterations and frozen.
2. Around it, each DORT variant is trained for ``--dort-iters`` iterations with every seed of
   ``--seeds`` (the seed fixes the data order and the initialisation of the refinement):

   * Table 5 analog (object motion, BEVDepth): ``static``, ``pred``, ``gt`` object motion and a
     1-frame control (``single_frame``: the current frame's local volume only, no temporal cost
     volume).
   * Table 4 analog (local volume): PGD alone, PGD + local volume (1 frame, 1 iteration), PGD +
     DORT; BEVDepth alone, BEVDepth + DORT (the ``pred`` row of Table 5).
   * Fig. 5 analog: ``pred`` and ``static`` evaluated after 0..5 refinement iterations (the model
     trained with 3; 0 is the proposals).
   * Tracking: every row carries AMOTA, AMOTP and recall of the same tracker fed the detector's
     boxes or DORT's refined boxes and velocities.
   * Motion at test time (a probe the paper does not have): the ``pred`` and ``gt`` models
     evaluated with another object motion, and with their current frame only, which shows whether
     a model reads its past frame at all and whether a better warp of it would help; and the
     ``static``, ``pred`` and ``gt`` models with the box-only Kalman update between iterations
     (``kalman_box``, ``RecurrentRefineHead.update``), against the paper's on the same weights.
3. Where ours differs from the paper (docs/paper_vs_ours.md), each option of ``ABLATIONS`` is
   trained like ``pred`` with the same seeds and compared with it: the camera-aligned grid, cells of
   exactly 0.8 m, a 3D RefineNet block, a larger class-aware assignment radius, and joint
   fine-tuning of the detector with DORT (``--ablations`` picks them; the paper's tables are written
   first).
4. ``--dort-extra-scenes N`` (default 0, the paper's protocol: DORT trains on the detector's
   training scenes): every DORT run also trains on the training split of an N-scene synthetic set
   made with another seed, which the detectors never see. On 8 training scenes the refinement
   memorises them after about 300 iterations; with 24 more it keeps improving up to 1000
   (docs/results.md, "Lever 2: more training scenes for DORT"). ``--dort-frames N`` (default: the
   config's 2, the paper's 1 past keyframe): DORT refines from N frames; the 2-frame detector lifts
   the others for it (``BEVDepth.lift_frames``), and they are cached apart. Runs under either
   option are named apart in ``--work-dir`` (e.g. ``bevdepth/pred_extra_scenes_30_frames3_seed0``),
   so one work dir keeps the runs of several protocols. ``--detector-extra-scenes``: the proposal
   detectors train on the extra scenes' training split too (``bevdepth/detector_extra_scenes_30``;
   the DORT runs around them are ``..._extra_scenes_30_shared_...``). ``--extra-val``: Table 5 is
   also scored on the extra scenes' val split (``table5_extra_val``, with the same comparisons),
   which no detector or DORT run trains on: 3x the samples of the main val split.
5. Each metric: mean +- standard deviation over seeds, and for each comparison the mean paired
   difference over seeds with its standard error (``dort_plugin.analysis.statistics``).

Writes ``<out>/paper_tables.json`` and ``<out>/paper_tables.md`` (the section docs/results.md
includes)::

    python benchmarks/paper_tables.py --out docs/results [--seeds 0 1 2] \\
        [--detector-iters 720] [--dort-iters 300] [--work-dir work_dirs/paper_tables] \\
        [--tables table5 table4 fig5 test_time] [--detectors bevdepth pgd] [--dort-extra-scenes 0] \\
        [--detector-extra-scenes] [--extra-val] [--dort-frames N]

``--detectors pgd --tables table4`` measures Table 4's PGD rows alone (PGD, PGD + local volume, PGD +
DORT), e.g. under another protocol, without training the BEVDepth detector and its variants.

``--smoke`` runs every stage for 2 iterations, 1 seed, on a tiny generated dataset (and 2 extra
scenes, 3 frames) in a temporary directory (its numbers mean nothing; it keeps the script running).
"""
from __future__ import annotations

import argparse
import copy
import hashlib
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dort_plugin import demo  # noqa: E402
from dort_plugin.analysis.statistics import holds, mean_std, paired_difference  # noqa: E402
from dort_plugin.utils.io import atomic_write_json, atomic_write_text  # noqa: E402

METRICS = ("mAP", "mATE", "mAVE", "NDS", "AMOTA", "AMOTP", "recall", "mATE_moving")
DETECTORS = {
    "bevdepth": dict(detector=demo.DETECTOR_CONFIG, dort=demo.DORT_CONFIG),
    "pgd": dict(detector=ROOT / "configs" / "pgd" / "pgd_r18_synthetic.py",
                dort=ROOT / "configs" / "dort" / "dort_pgd_r18_synthetic.py"),
}
# (detector, variant) -> (motion, config overrides). The 1-frame rows keep only the current frame.
VARIANTS = {
    ("bevdepth", "static"): ("static", {}),
    ("bevdepth", "pred"): ("pred", {}),
    ("bevdepth", "gt"): ("gt", {}),
    ("bevdepth", "single_frame"): ("pred", {"model.num_frames": 1}),
    ("pgd", "local_volume"): ("pred", {"model.num_frames": 1, "model.num_iters": 1}),
    ("pgd", "dort"): ("pred", {}),
}
# Where ours differs from the paper (docs/paper_vs_ours.md): each option trained like `pred` (BEVDepth,
# predicted motion, the same seeds) and compared with it, paired by seed.
# The class-aware radius: 4 m (the nuScenes matcher's widest threshold) for the vehicles, 3 m for the
# two-wheelers, 2 m for barriers, pedestrians and cones, in the class order of the synthetic set.
WIDE_RADII = (4.0, 4.0, 4.0, 4.0, 4.0, 2.0, 3.0, 3.0, 2.0, 2.0)
ABLATIONS = {
    "camera_axes": {"model.roi_extractor.axes": "camera"},
    "exact_cells": {"model.roi_extractor.cells": "exact"},
    "refine_3d": {"model.refine_head.num_3d_blocks": 1},
    "wide_assignment": {"model.assigner.max_distance": WIDE_RADII},
    "joint": {"model.freeze_proposal_detector": False, "model.cache_detector_outputs": False},
}
# Joint fine-tuning trains the detector again (no cache, about 3x a frozen run): measured once, with
# the first seed, as the issue asks; its comparison then has no standard error.
ABLATION_SEEDS = {"joint": 1}
ABLATION_METRICS = (("mATE_moving", -1), ("mATE", -1), ("NDS", +1))
# Does the model read the past frame, and does a better warp of it help? Each trained variant
# evaluated with another object motion at test time, or with the current frame only (its past
# frames dropped: the per-frame estimate of the current one alone). (trained, test) pairs.
TEST_TIME = {"static": {"model.roi_extractor.motion": "static"},
             "pred": {"model.roi_extractor.motion": "pred"},
             "gt": {"model.roi_extractor.motion": "gt"},
             "current_only": {"model.num_frames": 1},
             # Lever 8: the box moved by the Kalman gain of its own and the estimate's sigma, the
             # velocity by its whole residual (RecurrentRefineHead.update).
             "kalman_box": {"model.refine_head.update": "kalman",
                            "model.refine_head.kalman_attributes": (0, 1, 2, 3, 4, 5, 6)}}
TEST_TIME_PAIRS = (("pred", "static"), ("pred", "gt"), ("pred", "current_only"),
                   ("gt", "pred"), ("gt", "current_only"),
                   ("pred", "kalman_box"), ("static", "kalman_box"), ("gt", "kalman_box"))
TABLE5_VARIANTS = ("static", "pred", "gt", "single_frame")
FIG5_VARIANTS = ("pred", "static")
FIG5_ITERS = (0, 1, 2, 3, 4, 5)
# What ``--tables`` can pick; Table 5 is always measured (Table 4's BEVDepth row and the probes use it).
TABLES = ("table5", "table4", "fig5", "test_time")
# ``--dort-extra-scenes`` are generated with this seed (the main set has seed 0): new scenes, new tokens.
EXTRA_SCENES_SEED = 1
# Table 5's claims, as (a, b, metric, sign): a beats b when sign * (a - b) > 0.
TABLE5_CLAIMS = [
    ("gt", "pred", "mATE_moving", -1),
    ("pred", "static", "mATE_moving", -1),
    ("pred", "single_frame", "mATE_moving", -1),
    ("pred", "static", "mAVE", -1),
]
# The claims the paper makes, as (table, a, b, metric, sign); ``table5_extra_val`` is Table 5 scored on
# the extra set's val split (``--extra-val``).
COMPARISONS = [("table5", *claim) for claim in TABLE5_CLAIMS] + [
    ("table4.pgd", "dort", "proposal", "NDS", +1),
    ("table4.pgd", "local_volume", "proposal", "NDS", +1),
    ("table4.pgd", "dort", "local_volume", "NDS", +1),
    ("table4.bevdepth", "dort", "proposal", "NDS", +1),
    ("table4.bevdepth", "dort", "proposal", "AMOTA", +1),
    # The test-time probe: the trained model's own motion against another one, and against its
    # current frame alone (does the past frame help the model that was trained with it?).
    ("test_time.pred", "gt", "pred", "mATE_moving", -1),
    ("test_time.pred", "pred", "static", "mATE_moving", -1),
    ("test_time.pred", "pred", "current_only", "mATE_moving", -1),
    ("test_time.gt", "gt", "pred", "mATE_moving", -1),
    ("test_time.gt", "gt", "current_only", "mATE_moving", -1),
    # The Kalman update against the paper's, on the same weights.
    ("test_time.pred", "kalman_box", "pred", "NDS", +1),
    ("test_time.static", "kalman_box", "static", "NDS", +1),
    ("test_time.gt", "kalman_box", "gt", "NDS", +1),
] + [("table5_extra_val", *claim) for claim in TABLE5_CLAIMS]


class Stages:
    """Results of finished stages, one JSON file each in ``work``: a rerun skips them."""

    def __init__(self, work: Path):
        self.work = work
        work.mkdir(parents=True, exist_ok=True)
        self.seconds = 0.0   # the compute time of every stage used, when it was first run
        self.untimed = 0     # stages saved without their time (by an older version of this script)

    def run(self, name: str, spec: dict, fn):
        path = self.work / "stages" / f"{name}.json"
        if path.is_file():
            saved = json.loads(path.read_text())
            if saved.get("spec") == spec:
                self._count(saved.get("seconds"))
                return saved["result"]
        start = time.time()
        result = fn()
        seconds = time.time() - start
        self._count(seconds)
        path.parent.mkdir(parents=True, exist_ok=True)
        # Done once wholly on disk.
        atomic_write_json(path, dict(spec=spec, result=result, seconds=seconds), indent=2)
        return result

    def _count(self, seconds) -> None:
        if seconds is None:
            self.untimed += 1
        else:
            self.seconds += seconds


def row_of(res: dict) -> dict:
    """The metrics of one evaluation (``demo.evaluate_stage``'s result) that the tables report."""
    m = res["metrics"]
    return dict(res["row"], AMOTP=float(m["tracking/AMOTP"]), recall=float(m["tracking/RECALL"]))


def with_gt_annotations(cfg) -> None:
    """``motion='gt'`` looks the ground-truth velocity up at test time too."""
    pipeline = cfg.test_dataloader.dataset.pipeline
    if not any(p["type"] == "LoadAnnotations3D" for p in pipeline):
        pipeline.insert(1, dict(type="LoadAnnotations3D", classes=cfg.get("class_names")))


def train_detector(stages: Stages, name: str, root, work: Path, iters: int, extra_roots=()) -> tuple:
    """The frozen proposal detector ``name``: its config, checkpoint and evaluated row. With
    ``extra_roots`` it also trains on their training splits (``--detector-extra-scenes``), named apart."""
    suffix = protocol_suffix(extra_roots)
    det_cfg = demo.detector_config(root, work / name / f"detector{suffix}", iters, config=DETECTORS[name]["detector"],
                                   extra_train_roots=extra_roots)
    ckpt = Path(det_cfg.work_dir) / "latest.pth"

    def train():
        demo.train_stage(det_cfg, seed=0, progress=False)
        shutil.rmtree(demo.detector_cache_dir(ckpt), ignore_errors=True)  # outputs of an older detector
        res = demo.evaluate_stage(det_cfg, ckpt, det_cfg.work_dir, progress=False)
        return dict(row_of(res), usable=demo.detector_is_usable(res["metrics"]))

    row = stages.run(f"{name}_detector{suffix}", dict(iters=iters, config=digest(det_cfg)), train)
    if not row["usable"]:
        print(f"[paper_tables] WARNING: the {name} detector found nothing after {iters} iterations (no class "
              f"reaches AP {demo.MIN_DETECTOR_AP}): every row built on it is noise; use more --detector-iters",
              flush=True)
    return det_cfg, ckpt, row


def continued_detector(stages: Stages, det_cfg, det_ckpt, work: Path, iters: int, suffix: str = "") -> tuple:
    """Joint fine-tuning's control: the frozen detector trained alone ``iters`` more iterations (its
    own losses and augmented pipeline, DORT's optimiser and schedule), as long as the joint run
    trains it; its config, checkpoint and evaluated row."""
    cfg = copy.deepcopy(det_cfg)
    cfg.work_dir, cfg.load_from = str(work / "bevdepth" / f"detector_continued{suffix}"), str(det_ckpt)
    cfg.merge_from_dict(demo.schedule_options(iters, None))
    cfg.optim_wrapper = copy.deepcopy(demo.DORT_OPTIM_WRAPPER)
    cfg.param_scheduler = copy.deepcopy(demo.DORT_PARAM_SCHEDULER)
    ckpt = Path(cfg.work_dir) / "latest.pth"

    def train():
        demo.train_stage(cfg, seed=0, progress=False)
        shutil.rmtree(demo.detector_cache_dir(ckpt), ignore_errors=True)  # outputs of an older detector
        return row_of(demo.evaluate_stage(cfg, ckpt, cfg.work_dir, progress=False))

    spec = dict(iters=iters, detector=version_of(det_ckpt), config=digest(cfg))
    return cfg, ckpt, stages.run(f"bevdepth_detector_continued{suffix}", spec, train)


def protocol_suffix(extra_roots=(), num_frames=None, shared: bool = False) -> str:
    """What sets a DORT run's protocol apart from the paper's (DORT's extra training sets, ``shared``
    when the detector trained on them too, its frames), appended to the run's work dir and stage
    names ('' for the paper's protocol): a run under another protocol never overwrites the
    checkpoints and results of the first."""
    parts = ([Path(root).name for root in extra_roots] + (["shared"] if shared else [])
             + ([f"frames{num_frames}"] if num_frames else []))
    return "".join(f"_{part}" for part in parts)


def dort_variant_config(det_cfg, det_ckpt, detector: str, variant: str, seed: int, work: Path, iters: int,
                        extra_roots=(), num_frames=None, shared: bool = False):
    motion, overrides = VARIANTS[(detector, variant)]
    name = f"{variant}{protocol_suffix(extra_roots, num_frames, shared)}_seed{seed}"
    cfg = demo.dort_config(det_cfg, det_ckpt, motion, work / detector / name, iters,
                           config=DETECTORS[detector]["dort"], extra_train_roots=extra_roots, num_frames=num_frames)
    cfg.merge_from_dict(overrides)
    if motion == "gt":
        with_gt_annotations(cfg)
    return cfg


def ablation_config(det_cfg, det_ckpt, name: str, seed: int, work: Path, iters: int, extra_roots=(),
                    num_frames=None, shared: bool = False):
    """The BEVDepth `pred` variant with one option of ``ABLATIONS`` changed."""
    run_name = f"ablation_{name}{protocol_suffix(extra_roots, num_frames, shared)}_seed{seed}"
    cfg = demo.dort_config(det_cfg, det_ckpt, "pred", work / "bevdepth" / run_name, iters,
                           config=DETECTORS["bevdepth"]["dort"], extra_train_roots=extra_roots, num_frames=num_frames)
    cfg.merge_from_dict(ABLATIONS[name])
    if not cfg.model.get("cache_detector_outputs", True):
        # Joint training: the detector learns again, from its own (augmented) pipeline and losses.
        for part in demo.dataset_parts(cfg.train_dataloader.dataset):
            part["pipeline"] = copy.deepcopy(demo.dataset_parts(det_cfg.train_dataloader.dataset)[0]["pipeline"])
        cfg.model.pop("cache_dir", None)
    return cfg


def train_and_evaluate(stages: Stages, cfg, detector: str, variant: str, seed: int, iters: int) -> tuple:
    ckpt = Path(cfg.work_dir) / "latest.pth"

    def run():
        demo.train_stage(cfg, seed=seed, progress=False)
        return row_of(demo.evaluate_stage(cfg, ckpt, cfg.work_dir, progress=False))

    spec = dict(iters=iters, seed=seed, detector=version_of(cfg.model.proposal_checkpoint), config=digest(cfg))
    return stages.run(f"{detector}_{variant}_seed{seed}", spec, run), ckpt


def evaluate_with(stages: Stages, cfg, ckpt, stage: str, out_name: str, overrides: dict, spec: dict) -> dict:
    """The metrics of a trained DORT evaluated with ``overrides`` of its config (into
    ``<work_dir>/<out_name>``), kept as the stage ``stage``."""
    def run():
        c = copy.deepcopy(cfg)
        c.merge_from_dict(overrides)
        if c.model.roi_extractor.get("motion") == "gt":
            with_gt_annotations(c)
        out = Path(cfg.work_dir) / out_name
        out.mkdir(parents=True, exist_ok=True)
        return row_of(demo.evaluate_stage(c, ckpt, out, progress=False))

    return stages.run(stage, dict(spec, ckpt=version_of(ckpt)), run)


def evaluate_after_iterations(stages: Stages, cfg, ckpt, name: str, num_iters: int) -> dict:
    """The metrics of a trained DORT evaluated with ``num_iters`` refinement iterations."""
    return evaluate_with(stages, cfg, ckpt, f"{name}_iters{num_iters}", f"iters_{num_iters}",
                         {"model.num_iters": num_iters}, dict(num_iters=num_iters))


def evaluate_on(stages: Stages, cfg, ckpt, name: str, root) -> dict:
    """The metrics of a trained DORT on the val split of the dataset at ``root`` (``--extra-val``)."""
    where = {"val_dataloader.dataset.root": str(root), "test_dataloader.dataset.root": str(root)}
    return evaluate_with(stages, cfg, ckpt, f"{name}_val_{Path(root).name}", f"val_{Path(root).name}", where,
                         dict(val_root=str(root)))


def evaluate_test_time(stages: Stages, cfg, ckpt, name: str, test: str) -> dict:
    """The metrics of a trained DORT evaluated with the test-time setting ``TEST_TIME[test]``."""
    return evaluate_with(stages, cfg, ckpt, f"{name}_test_{test}", f"test_{test}", TEST_TIME[test],
                         dict(test=TEST_TIME[test]))


def digest(cfg) -> str:
    """A short hash of what a stage trains (model, schedule, optimiser, hooks, and the training
    scenes when DORT has more than the detector's): a stage trained under another config is stale.
    The pipeline is left out: it drops the images once the cache is full."""
    keys = ("model", "train_cfg", "optim_wrapper", "param_scheduler", "custom_hooks")
    what = {k: cfg.to_dict().get(k) for k in keys}
    parts = demo.dataset_parts(cfg.train_dataloader.dataset) if "train_dataloader" in cfg else []
    if len(parts) > 1:
        what["train_data"] = [(str(p["root"]), p["split"]) for p in parts]
    text = json.dumps(what, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def version_of(checkpoint) -> str:
    """Names one version of a checkpoint: a stage built on it is stale once it is rewritten."""
    path = Path(checkpoint)
    return f"{path}@{path.stat().st_mtime_ns}" if path.is_file() else f"{path}@absent"


def per_seed(rows: list) -> dict:
    """``{metric: [value per seed]}`` of a list of rows (one per seed)."""
    return {m: [float(r[m]) for r in rows] for m in METRICS}


def lookup(tables: dict, table: str) -> dict | None:
    """The rows of ``table`` (a dotted path, e.g. ``table4.pgd``), None where it was not measured."""
    node = tables
    for key in table.split("."):
        node = node.get(key)
        if node is None:
            return None
    return node


def comparisons(tables: dict) -> list:
    """The paired comparisons of ``COMPARISONS`` whose table was measured."""
    out = []
    for table, a, b, metric, sign in COMPARISONS:
        rows = lookup(tables, table)
        if rows is None:
            continue
        d = paired_difference(rows[a][metric], rows[b][metric])
        out.append(dict(table=table, a=a, b=b, metric=metric, better="lower" if sign < 0 else "higher",
                        mean=d["mean"], se=d["se"], n=d["n"], holds_2se=holds(d, sign)))
    return out


def fmt(values: list, digits: int = 4) -> str:
    s = mean_std(values)
    return f"{s['mean']:.{digits}f}" if s["n"] == 1 or s["std"] != s["std"] else \
        f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}"


def markdown(result: dict) -> str:
    meta = result["meta"]
    unusable = [d for d, ok in meta["detectors_usable"].items() if not ok]
    lines = ([f"**NOT A RESULT: the {', '.join(unusable)} detector(s) found nothing; the rows built on them "
              "are noise.**", ""] if unusable else [])
    lines += [f"Seeds {meta['seeds']}; detectors trained once for {meta['detector_iters']} iterations "
             f"(seed 0) and frozen; each DORT variant {meta['dort_iters']} iterations per seed"
             + (f", on the detectors' training scenes plus the training split of a "
                f"{meta['dort_extra_scenes']}-scene set "
                + ("the detectors trained on too" if meta.get("detector_extra_scenes") else "they never saw")
                if meta.get("dort_extra_scenes") else "")
             + (f", refining from {meta['dort_frames']} frames (the current keyframe and "
                f"{meta['dort_frames'] - 1} past ones)" if meta.get("dort_frames") else "")
             + "; "
             f"{meta['stage_minutes']:.0f} min of stages"
             + (f" (and {meta['untimed_stages']} stages saved without their time)" if meta["untimed_stages"] else "")
             + f", this run {meta['wall_minutes']:.0f} min, on {meta['machine']}; commit {meta['commit']}. "
             "Mean ± standard deviation over seeds (the frozen detectors' rows are single runs).", ""]
    cols = ("mAP", "mATE", "mAVE", "NDS", "AMOTA", "mATE_moving")
    head = "| row | " + " | ".join(cols) + " |"
    sep = "| --- |" + " --- |" * len(cols)
    for table, title in (("table5", "Table 5 analog (object motion, BEVDepth-style proposals)"),
                         ("table5_extra_val", "Table 5 analog on the val split of the extra scenes (the same "
                          "runs; scenes no detector or DORT trained on)")):
        if table in result:
            lines += [f"**{title}**", "", head, sep]
            for v, r in result[table].items():
                lines.append(f"| {v} | " + " | ".join(fmt(r[c]) for c in cols) + " |")
            lines.append("")
    if "table4" in result:
        lines += ["**Table 4 analog (local volume)**", "", head, sep]
        for det, rows in result["table4"].items():
            for v, r in rows.items():
                lines.append(f"| {det} {v} | " + " | ".join(fmt(r[c]) for c in cols) + " |")
    if "fig5" in result:
        lines += ["", "**Fig. 5 analog (after each refinement iteration; 0 = the proposals)**", "",
                  "| motion | iteration | mATE | mATE_moving | mAVE | NDS |", "| --- | --- | --- | --- | --- | --- |"]
        for motion, per_iter in result["fig5"].items():
            for k, r in per_iter.items():
                lines.append(f"| {motion} | {k} | "
                             + " | ".join(fmt(r[c]) for c in ("mATE", "mATE_moving", "mAVE", "NDS")) + " |")
    if "test_time" in result:
        lines += ["", "**Motion at test time (each trained variant evaluated with another motion, or with "
                  "its current frame only)**", "", "| trained | test | " + " | ".join(cols) + " |",
                  "| --- | --- |" + " --- |" * len(cols)]
        for trained, tests in result["test_time"].items():
            for test, r in tests.items():
                lines.append(f"| {trained} | {test} | " + " | ".join(fmt(r[c]) for c in cols) + " |")
    lines += ["", "**Comparisons (paired over seeds)**", "",
              "| comparison | metric | mean difference ± SE | holds at 2 SE |", "| --- | --- | --- | --- |"]
    for c in result["comparisons"]:
        lines.append(f"| {c['table']}: {c['a']} vs {c['b']} ({c['better']} is better) | {c['metric']} | "
                     f"{c['mean']:+.4f} ± {c['se']:.4f} | {'yes' if c['holds_2se'] else 'no'} |")
    if "ablations" in result:
        lines += ["", "**Where ours differs from the paper (BEVDepth, `pred` motion, one option changed)**", "",
                  head, sep]
        for v, r in result["ablations"].items():
            lines.append(f"| {v} | " + " | ".join(fmt(r[c]) for c in cols) + " |")
        lines += ["", "| option vs `pred` (`joint_control`: DORT `pred` around `detector_continued`, the "
                  "detector trained alone as long as `joint` trains it) | metric | mean difference ± SE | "
                  "better at 2 SE |",
                  "| --- | --- | --- | --- |"]
        for c in result["ablation_comparisons"]:
            spread = f"± {c['se']:.4f}" if c["n"] > 1 else "(1 seed: no SE)"
            lines.append(f"| {c['ablation']} ({c['better']} is better) | {c['metric']} | "
                         f"{c['mean']:+.4f} {spread} | {'yes' if c['holds_2se'] else 'no'} |")
    return "\n".join(lines) + "\n"


def commit_id() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run(args, root, work: Path, out: Path, dataset_size: dict) -> dict:
    start = time.time()
    root = demo.ensure_dataset(root, **dataset_size)
    stages = Stages(work)
    # Without Table 4 only the BEVDepth detector and its Table 5 variants are trained; without the
    # BEVDepth detector (``--detectors pgd``), Table 4's PGD rows alone.
    needed = [d for d in DETECTORS if d in args.detectors and (d == "bevdepth" or "table4" in args.tables)]
    if not needed:
        raise ValueError(f"paper_tables: nothing to measure with --detectors {' '.join(args.detectors)} and "
                         f"--tables {' '.join(args.tables)} (the PGD detector has rows in table4 only)")
    bevdepth = "bevdepth" in needed   # Table 5, Fig. 5, the test-time probe and the ablations build on it
    if not bevdepth:
        print("[paper_tables] no BEVDepth detector: Table 5, Fig. 5, the test-time probe and the ablations are "
              "not measured", flush=True)
    # DORT's own extra training scenes (another seed of the generator), which the detectors never see
    # unless ``--detector-extra-scenes``.
    extra = [demo.ensure_dataset(work / f"extra_scenes_{args.dort_extra_scenes}", **dict(
        dataset_size, scenes=args.dort_extra_scenes, seed=EXTRA_SCENES_SEED))] if args.dort_extra_scenes else []
    detector_extra = extra if args.detector_extra_scenes else []
    detectors = {name: train_detector(stages, name, root, work, args.detector_iters, detector_extra)
                 for name in needed}
    # In the names of every DORT run and evaluation.
    suffix = protocol_suffix(extra, args.dort_frames, shared=bool(detector_extra))
    rows, checkpoints = {}, {}
    for seed in args.seeds:
        for (det, variant) in (v for v in VARIANTS if v[0] in needed):
            det_cfg, det_ckpt, _ = detectors[det]
            cfg = dort_variant_config(det_cfg, det_ckpt, det, variant, seed, work, args.dort_iters, extra,
                                      args.dort_frames, bool(detector_extra))
            print(f"[paper_tables] {det} {variant} seed {seed}", flush=True)
            row, ckpt = train_and_evaluate(stages, cfg, det, variant + suffix, seed, args.dort_iters)
            rows.setdefault((det, variant), []).append(row)
            checkpoints[(det, variant, seed)] = (cfg, ckpt)
    tables = {}
    if bevdepth:
        tables["table5"] = {v: per_seed(rows[("bevdepth", v)]) for v in TABLE5_VARIANTS}
    if bevdepth and args.extra_val:   # the same runs on the extra set's val split, unseen in training
        tables["table5_extra_val"] = {v: per_seed([
            evaluate_on(stages, *checkpoints[("bevdepth", v, seed)], f"bevdepth_{v}{suffix}_seed{seed}", extra[0])
            for seed in args.seeds]) for v in TABLE5_VARIANTS}
    if "table4" in args.tables:
        tables["table4"] = {}
        if "pgd" in needed:
            tables["table4"]["pgd"] = {"proposal": per_seed([detectors["pgd"][2]]),
                                       "local_volume": per_seed(rows[("pgd", "local_volume")]),
                                       "dort": per_seed(rows[("pgd", "dort")])}
        if bevdepth:
            tables["table4"]["bevdepth"] = {"proposal": per_seed([detectors["bevdepth"][2]]),
                                            "dort": tables["table5"]["pred"]}
    fig5 = {}
    for variant in FIG5_VARIANTS if "fig5" in args.tables and bevdepth else ():
        per_iter = {}
        for k in args.fig5_iters:
            seeds_rows = []
            for seed in args.seeds:
                cfg, ckpt = checkpoints[("bevdepth", variant, seed)]
                name = f"bevdepth_{variant}{suffix}_seed{seed}"
                seeds_rows.append(evaluate_after_iterations(stages, cfg, ckpt, name, k))
            per_iter[str(k)] = per_seed(seeds_rows)
        fig5[variant] = per_iter
    test_time = {}
    for trained, test in TEST_TIME_PAIRS if "test_time" in args.tables and bevdepth else ():
        runs = [evaluate_test_time(stages, *checkpoints[("bevdepth", trained, seed)],
                                   f"bevdepth_{trained}{suffix}_seed{seed}", test) for seed in args.seeds]
        test_time.setdefault(trained, {trained: tables["table5"][trained]})[test] = per_seed(runs)
    if test_time:
        tables["test_time"] = test_time
    result = dict(tables, **(dict(fig5=fig5) if fig5 else {}), comparisons=comparisons(tables),
                  meta=dict(seeds=list(args.seeds), detector_iters=args.detector_iters, dort_iters=args.dort_iters,
                            detectors=needed, dort_extra_scenes=args.dort_extra_scenes, dort_frames=args.dort_frames,
                            detector_extra_scenes=bool(detector_extra), extra_val=bool(args.extra_val),
                            wall_minutes=(time.time() - start) / 60, commit=commit_id(),
                            stage_minutes=stages.seconds / 60, untimed_stages=stages.untimed,
                            detectors_usable={d: bool(v[2]["usable"]) for d, v in detectors.items()},
                            machine=args.machine))
    write(result, out, start)  # the paper's tables first: the ablations below take long
    if args.ablations and bevdepth:
        det_cfg, det_ckpt, _ = detectors["bevdepth"]
        ablations = {"pred": tables["table5"]["pred"]}
        for name in args.ablations:
            runs = []
            for seed in args.seeds[:ABLATION_SEEDS.get(name)]:
                print(f"[paper_tables] ablation {name} seed {seed}", flush=True)
                cfg = ablation_config(det_cfg, det_ckpt, name, seed, work, args.dort_iters, extra, args.dort_frames,
                                      bool(detector_extra))
                runs.append(train_and_evaluate(stages, cfg, "bevdepth", f"ablation_{name}{suffix}", seed,
                                               args.dort_iters)[0])
            ablations[name] = per_seed(runs)
        if "joint" in args.ablations:
            # The control: DORT `pred`, frozen, around the detector trained alone as long as joint trains it.
            cont_cfg, cont_ckpt, cont_row = continued_detector(stages, det_cfg, det_ckpt, work, args.dort_iters,
                                                               protocol_suffix(detector_extra))
            seed = args.seeds[0]
            print(f"[paper_tables] ablation joint_control seed {seed}", flush=True)
            cfg = demo.dort_config(cont_cfg, cont_ckpt, "pred", work / "bevdepth" / f"joint_control{suffix}_seed{seed}",
                                   args.dort_iters, config=DETECTORS["bevdepth"]["dort"], extra_train_roots=extra,
                                   num_frames=args.dort_frames)
            ablations["detector_continued"] = per_seed([cont_row])
            ablations["joint_control"] = per_seed(
                [train_and_evaluate(stages, cfg, "bevdepth", f"joint_control{suffix}", seed, args.dort_iters)[0]])
        result["ablations"] = ablations
        result["ablation_comparisons"] = [   # paired with `pred` of the same seeds
            dict(ablation=name, metric=m, better="lower" if sign < 0 else "higher", **d, holds_2se=holds(d, sign))
            for name in args.ablations for m, sign in ABLATION_METRICS
            for d in [paired_difference(ablations[name][m], ablations["pred"][m][:len(ablations[name][m])])]]
        if "joint_control" in ablations:   # joint against the detector trained as long, then frozen
            result["ablation_comparisons"] += [
                dict(ablation="joint vs joint_control", metric=m, better="lower" if sign < 0 else "higher", **d,
                     holds_2se=holds(d, sign))
                for m, sign in ABLATION_METRICS
                for d in [paired_difference(ablations["joint"][m], ablations["joint_control"][m])]]
        result["meta"].update(wall_minutes=(time.time() - start) / 60, stage_minutes=stages.seconds / 60,
                              untimed_stages=stages.untimed)
        write(result, out, start)
    return result


def write(result: dict, out: Path, start: float) -> None:
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "paper_tables.json", result, indent=2)
    atomic_write_text(out / "paper_tables.md", markdown(result))
    print(markdown(result))
    print(f"[paper_tables] wrote {out / 'paper_tables.json'} and {out / 'paper_tables.md'} "
          f"after {(time.time() - start) / 60:.1f} min", flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/results", help="where paper_tables.json / .md go")
    parser.add_argument("--root", default="data/synthetic", help="the synthetic dataset (generated when absent)")
    parser.add_argument("--work-dir", default="work_dirs/paper_tables", help="checkpoints and finished stages")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--detector-iters", type=int, default=2 * demo.DETECTOR_ITERS)
    parser.add_argument("--dort-iters", type=int, default=demo.DORT_ITERS)
    parser.add_argument("--dort-extra-scenes", type=int, default=0,
                        help="DORT also trains on the training split (0.8 N scenes) of an N-scene synthetic set "
                             "the detectors never saw (0: on their training scenes only)")
    parser.add_argument("--detector-extra-scenes", action="store_true",
                        help="the proposal detectors train on the extra scenes' training split too (needs "
                             "--dort-extra-scenes; detector and runs named apart)")
    parser.add_argument("--extra-val", action="store_true",
                        help="also score Table 5 on the extra scenes' val split, which nothing trains on (needs "
                             "--dort-extra-scenes)")
    parser.add_argument("--dort-frames", type=int, default=None,
                        help="frames DORT refines from, the current one first (default: its config's, 2); "
                             "the BEVDepth detector lifts those beyond its own 2 for it")
    parser.add_argument("--tables", nargs="+", default=list(TABLES), choices=TABLES,
                        help="what to measure (Table 5 always, with the BEVDepth detector; without table4 the PGD "
                             "detector is not trained)")
    parser.add_argument("--detectors", nargs="+", default=list(DETECTORS), choices=list(DETECTORS),
                        help="the proposal detectors measured (pgd alone: Table 4's PGD rows, nothing of Table 5, "
                             "Fig. 5, the test-time probe or the ablations, which build on BEVDepth)")
    parser.add_argument("--fig5-iters", type=int, nargs="+", default=list(FIG5_ITERS))
    parser.add_argument("--ablations", nargs="*", default=list(ABLATIONS), choices=list(ABLATIONS),
                        help="the options of docs/paper_vs_ours.md measured against `pred` (none: skip)")
    parser.add_argument("--machine", default="the 2-core CPU machine", help="named in the tables' caption")
    parser.add_argument("--smoke", action="store_true", help="2 iterations, 1 seed, a tiny dataset")
    args = parser.parse_args(argv)
    if "bevdepth" not in args.detectors and "table4" not in args.tables:
        parser.error("--detectors pgd measures Table 4's PGD rows only: add table4 to --tables")
    if (args.detector_extra_scenes or args.extra_val) and not args.dort_extra_scenes and not args.smoke:
        parser.error("--detector-extra-scenes and --extra-val use the extra scenes: give --dort-extra-scenes N")
    if len(args.seeds) < 3 and not args.smoke:
        print(f"paper_tables: warning: {len(args.seeds)} seed(s); a comparison needs at least 3 to be judged",
              file=sys.stderr)
    if args.smoke:
        args.seeds, args.detector_iters, args.dort_iters, args.fig5_iters = [0], 2, 2, [0, 1]
        args.dort_extra_scenes, args.dort_frames = 2, 3  # the extra-scenes and longer-history paths run too
        args.detector_extra_scenes = args.extra_val = True
        with tempfile.TemporaryDirectory() as tmp:
            run(args, Path(tmp) / "data", Path(tmp) / "work", Path(tmp) / "out",
                dict(scenes=2, samples_per_scene=3))
        return 0
    run(args, args.root, Path(args.work_dir), Path(args.out), {})
    return 0


if __name__ == "__main__":
    sys.exit(main())
