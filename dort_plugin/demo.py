"""The demo: synthetic data -> proposal detector -> DORT (static vs predicted motion) -> metrics,
tracks and pictures, in one call (``dort demo``).

Stages (each a plain function, so benchmarks reuse them):

1. :func:`ensure_dataset` generates the synthetic nuScenes-layout dataset and its info cache.
2. :func:`train_stage` trains a config for its schedule: a number of iterations by default
   (``train_cfg.max_iters``), so that a seed fixes the result whatever the machine's load; a
   wall-clock budget (``train_cfg.max_minutes``) only when asked for (``--budget-minutes``).
3. The proposal detector is the 2-keyframe BEVDepth-style model (its past frame is aligned by ego
   motion only: the paper's "assumed static" baseline). DORT wraps it frozen, reuses its frustum,
   and is trained twice: ``motion='static'`` and ``motion='pred'``. The detector's outputs on the
   training set are computed once (:func:`fill_detector_cache`) and shared by both variants.
4. :func:`evaluate_stage` runs inference with tracking and scores detection, tracking, and the
   translation error over moving objects only (:func:`moving_only`).

The default iteration counts (:data:`DETECTOR_ITERS`, :data:`DORT_ITERS`) make the README's
command end in 8-12 minutes on a quiet 2-core machine, set-up included, by the CPU (docs/results.md).
"""
from __future__ import annotations

import copy
import shutil
import time
from pathlib import Path

import numpy as np

from dort_plugin.utils.io import atomic_write_json
from registry import Config

REPO = Path(__file__).resolve().parents[1]
DETECTOR_CONFIG = REPO / "configs" / "bevdepth" / "bevdepth_r18_2key_synthetic.py"
DORT_CONFIG = REPO / "configs" / "dort" / "dort_bevdepth_r18_synthetic.py"  # wraps DETECTOR_CONFIG
DEFAULT_ROOT = Path("data/synthetic")
VERSION = "v1.0-trainval"
MOVING_SPEED = 0.5  # m/s: above this a ground-truth object counts as moving
DETECTOR_ITERS = 360  # iterations of batch 2 (about 5 min on 2 quiet cores)
DORT_ITERS = 300  # per DORT variant (about 2 min each with the detector's outputs cached)
# Below this best class AP the detector found nothing: its table would be noise, not a result.
MIN_DETECTOR_AP = 0.01


def schedule_options(iters: int | None = None, minutes: float | None = None) -> dict:
    """``train_cfg`` overrides for a stage that trains ``iters`` iterations, or for ``minutes`` of
    wall clock when ``iters`` is None (then the result depends on the machine's load)."""
    if iters is None and minutes is None:
        raise ValueError("a training stage needs iters or minutes")
    if iters is not None and int(iters) < 1:
        raise ValueError(f"iters must be >= 1, got {iters}")
    # The schedule, not the epoch count, ends training; no evaluation or epoch checkpoints inside it.
    return {"train_cfg.max_iters": None if iters is None else int(iters),
            "train_cfg.max_minutes": None if iters is not None else float(minutes),
            "train_cfg.max_epochs": 100000, "train_cfg.val_interval": 0}


def _eta_hook(cfg: Config, name: str) -> None:
    """Adds an :class:`~dort_plugin.engine.eta.EtaHook` so an iteration schedule says when it ends."""
    if cfg.train_cfg.get("max_iters"):
        cfg.custom_hooks = list(cfg.get("custom_hooks", [])) + [dict(type="EtaHook", name=name)]
SCORE_THR = 0.3  # the pictures draw predictions scoring at least this (the tracker's threshold)


def ensure_dataset(root, scenes: int = 10, seed: int = 0, samples_per_scene: int = 20, progress: bool = True) -> Path:
    """The synthetic dataset at ``root`` (generated when absent) with its JSON info cache."""
    from dort_plugin.datasets.info_cache import create_infos, default_info_file
    from dort_plugin.datasets.synthetic import generate_synthetic_dataset

    root = Path(root)
    if not (root / VERSION / "sample.json").is_file():
        print(f"[demo] generating the synthetic dataset ({scenes} scenes) in {root}")
        generate_synthetic_dataset(root, num_scenes=scenes, samples_per_scene=samples_per_scene, seed=seed,
                                   version=VERSION, progress=progress)
    if not default_info_file(root, VERSION).is_file():
        create_infos(root, VERSION)
    return root


def _set_root(cfg: Config, root) -> None:
    for key in ("train_dataloader", "val_dataloader", "test_dataloader"):
        if key in cfg:
            cfg[key]["dataset"]["root"] = str(root)


def detector_config(root, work_dir, iters: int | None = DETECTOR_ITERS, minutes: float | None = None,
                    config=DETECTOR_CONFIG, extra_train_roots=()) -> Config:
    """A proposal detector config (default: the demo's) on ``root``, trained ``iters`` iterations
    (or ``minutes``), on the training splits of ``extra_train_roots`` too (see :func:`with_extra_scenes`)."""
    cfg = Config.fromfile(str(config))
    _set_root(cfg, root)
    if extra_train_roots:
        cfg.train_dataloader.dataset = with_extra_scenes(cfg.train_dataloader.dataset, extra_train_roots)
    cfg.work_dir = str(work_dir)
    cfg.merge_from_dict(schedule_options(iters, minutes))
    _eta_hook(cfg, "detector")
    return cfg


def with_extra_scenes(dataset_cfg, roots) -> dict:
    """A training set that reads ``dataset_cfg`` and then the same split, pipeline and options of
    each dataset at ``roots`` (a ``ConcatDataset``)."""
    own = dataset_cfg.to_dict() if hasattr(dataset_cfg, "to_dict") else copy.deepcopy(dict(dataset_cfg))
    return dict(type="ConcatDataset", datasets=[own] + [dict(copy.deepcopy(own), root=str(root)) for root in roots])


def detector_cache_dir(det_checkpoint, frames: int | None = None) -> Path:
    """Where DORT keeps the detector's outputs: beside its checkpoint. It belongs to those weights
    (DORT refuses it for others), so whoever retrains the detector there clears it first. A DORT
    with more ``frames`` than the detector's own keeps its longer frusta in a folder inside."""
    cache = Path(det_checkpoint).parent / "dort_cache"
    return cache if frames is None else cache / f"frames_{int(frames)}"


# DORT's optimiser and schedule in the demo (AdamW, a 50-iteration warm-up, then constant).
DORT_OPTIM_WRAPPER = dict(optimizer=dict(type="AdamW", lr=1e-3, weight_decay=1e-2),
                          clip_grad=dict(max_norm=35, norm_type=2))
DORT_PARAM_SCHEDULER = [dict(type="LinearLR", start_factor=0.1, by_epoch=False, begin=0, end=50)]


def dort_config(det_cfg: Config, det_checkpoint, motion: str, work_dir, iters: int | None = DORT_ITERS,
                minutes: float | None = None, config=DORT_CONFIG, extra_train_roots=(),
                num_frames: int | None = None) -> Config:
    """A DORT config (default ``configs/dort/dort_bevdepth_r18_synthetic.py``) around the trained,
    frozen detector of ``det_cfg`` / ``det_checkpoint``.

    When DORT reuses the detector's frustum (a BEVDepth-style detector), the detector's frustum and
    proposals are cached per training sample (DORT's ``cache_detector_outputs``), on disk next to
    the detector's checkpoint, so the refinement trains many more iterations in the same time and
    a second variant does not run the detector at all; the training pipeline is therefore the
    deterministic test pipeline plus annotations, and once the cache holds every training sample it
    loads no images (the geometry alone). A detector without a frustum (PGD-style) gets DORT's own
    view transformer, trained here with its depth loss: its config's own (augmented) training
    pipeline is kept.

    ``extra_train_roots``: more datasets (roots in the same layout, e.g. synthetic sets made with
    other seeds) whose training splits DORT trains on too, after the detector's own
    (a ``ConcatDataset``). Unless the detector trained on them too (``detector_config``'s
    ``extra_train_roots``), it never saw them, so their proposals carry the errors it makes on new
    scenes; either way the refinement has more than the detector's few scenes to learn from.

    ``num_frames``: the frames DORT refines from (None: the config's). More than the detector's
    own: the datasets load them, the detector lifts the others too, and they are cached apart.
    """
    cfg = Config.fromfile(str(config))
    _set_root(cfg, dataset_parts(det_cfg.train_dataloader.dataset)[0]["root"])  # the detector's own scenes
    cfg.merge_from_dict({"model.proposal_checkpoint": str(det_checkpoint), "model.roi_extractor.motion": motion})
    longer = num_frames is not None and num_frames > det_cfg.model.get("num_frames", 1)
    if num_frames is not None:
        cfg.model.num_frames = int(num_frames)
        for loader in ("train_dataloader", "val_dataloader", "test_dataloader"):
            dataset = cfg[loader].dataset
            dataset.num_frames = max(int(num_frames), dataset.get("num_frames", 1))
    if not cfg.model.get("view_transformer"):
        cfg.merge_from_dict({"model.cache_detector_outputs": True, "model.cache_dir": str(
            detector_cache_dir(det_checkpoint, num_frames if longer else None))})
        train_pipeline = [p for p in det_cfg.test_dataloader.dataset.pipeline if p["type"] != "PackDetInputs"]
        train_pipeline.insert(1, dict(type="LoadAnnotations3D", classes=det_cfg.get("class_names")))
        train_pipeline.append(dict(type="PackDetInputs"))
        cfg.train_dataloader.dataset.pipeline = train_pipeline
        cfg.train_dataloader.sampler = dict(type="DefaultSampler", shuffle=True)
    if extra_train_roots:
        cfg.train_dataloader.dataset = with_extra_scenes(cfg.train_dataloader.dataset, extra_train_roots)
    if cfg.model.get("cache_detector_outputs") and _cache_is_complete(cfg, det_checkpoint):
        for part in dataset_parts(cfg.train_dataloader.dataset):
            part["pipeline"] = [dict(p, with_images=False) if p["type"] == "LoadMultiViewImages" else p
                                for p in part["pipeline"]]
    cfg.optim_wrapper, cfg.param_scheduler = copy.deepcopy(DORT_OPTIM_WRAPPER), copy.deepcopy(DORT_PARAM_SCHEDULER)
    cfg.work_dir = str(work_dir)
    cfg.merge_from_dict(schedule_options(iters, minutes))
    _eta_hook(cfg, f"DORT {motion}")
    return cfg


def _cache_is_complete(cfg: Config, det_checkpoint) -> bool:
    """Whether DORT's detector cache (``model.cache_dir``) covers its whole training set."""
    import dort_plugin.datasets  # noqa: F401  (registers the dataset)
    from dort_plugin.models.detectors.detector_cache import cache_covers
    from dort_plugin.registry import DATASETS

    if not Path(cfg.model.cache_dir).is_dir():
        return False
    tokens = [info["token"] for part in dataset_parts(cfg.train_dataloader.dataset)
              for info in DATASETS.build(dict(part, pipeline=[])).infos]
    return cache_covers(cfg.model.cache_dir, det_checkpoint, tokens)


def dataset_parts(dataset_cfg) -> list:
    """The dataset configs a training set reads: its parts for a ``ConcatDataset``, else itself."""
    if dataset_cfg.get("type") == "ConcatDataset":
        return list(dataset_cfg["datasets"])
    return [dataset_cfg]


def fill_detector_cache(cfg: Config, progress: bool = True) -> float:
    """Runs the frozen detector once over DORT's training set, filling its disk cache
    (``model.cache_dir``), so that every DORT variant then trains for its whole budget on the
    refinement alone (a fair comparison: none pays for the detector). Returns the seconds taken."""
    import torch
    from tqdm import tqdm

    from dort_plugin.engine.runner import Runner, move_to_device

    start = time.time()
    runner = Runner(cfg, work_dir=cfg.work_dir, progress=progress)
    model = runner.model.train()  # the cache is filled on the training path
    loader = runner.build_dataloader(cfg.train_dataloader, train=False)
    with torch.no_grad():
        for batch in tqdm(loader, desc="detector cache", disable=not progress, dynamic_ncols=True, leave=False):
            model.extract_feat(move_to_device(batch, runner.device))
    return time.time() - start


def train_stage(cfg: Config, seed: int = 0, progress: bool = True) -> Path:
    """Trains ``cfg`` (its ``train_cfg`` schedule) and returns the final checkpoint."""
    from dort_plugin.engine.runner import Runner
    runner = Runner(cfg, work_dir=cfg.work_dir, seed=seed, progress=progress)
    runner.train()
    return Path(cfg.work_dir) / "latest.pth"


def moving_only(infos, min_speed: float = MOVING_SPEED) -> list:
    """Copies of ``infos`` whose ground truth keeps only objects moving faster than ``min_speed``
    (m/s); scoring predictions against them gives the TP errors (mATE) over moving objects."""
    out = []
    for info in infos:
        ann = info["ann"]
        boxes = np.asarray(ann["boxes"], dtype=np.float64).reshape(-1, 9)
        speed = np.hypot(boxes[:, 7], boxes[:, 8])
        keep = np.flatnonzero(np.nan_to_num(speed, nan=0.0) > min_speed)
        new_ann = {k: ([v[i] for i in keep] if isinstance(v, list) else np.asarray(v)[keep])
                   for k, v in ann.items()}
        out.append(dict(info, ann=new_ann))
    return out


def evaluate_stage(cfg: Config, checkpoint, out_dir, progress: bool = True) -> dict:
    """Inference with tracking; detection + tracking metrics and mATE over moving objects."""
    from dort_plugin.apis.inference import evaluate_checkpoint
    from dort_plugin.evaluation.metric import NuScenesMetric

    out_dir = Path(out_dir)
    res = evaluate_checkpoint(cfg, checkpoint, out=out_dir / "detections.json", track=True,
                              track_out=out_dir / "tracks.json", progress=progress)
    moving = NuScenesMetric().evaluate(res["predictions"], moving_only(res["infos"]))
    m = res["metrics"]
    row = dict(mAP=m["mAP"], mATE=m["mATE"], mAVE=m["mAVE"], NDS=m["NDS"], AMOTA=m["tracking/AMOTA"],
               mATE_moving=moving["mATE"])
    atomic_write_json(out_dir / "metrics.json", dict(row=row, summaries=res["summaries"]), indent=2)
    res["row"] = row
    return res


def format_table(rows: dict) -> str:
    cols = ("mAP", "mATE", "mAVE", "NDS", "AMOTA", "mATE_moving")
    head = "method".ljust(26) + "".join(c.rjust(12) for c in cols)
    lines = [head, "-" * len(head)]
    for name, row in rows.items():
        lines.append(name.ljust(26) + "".join(f"{row[c]:12.4f}" for c in cols))
    return "\n".join(lines)


def pictures(root, out_dir, infos, predictions, tracks_json, version: str = VERSION, proposals=None) -> list:
    """Six cameras with GT, proposals (``proposals``: the detector's predictions) and DORT boxes,
    a BEV plot of a scene's tracks, the depth-bias plot."""
    import cv2

    from dort_plugin.apis.depth_bias import depth_bias_report
    from dort_plugin.apis.visualize import read_results, render_sample, render_scene
    from dort_plugin.datasets.nuscenes_dataset import NuScenesDataset

    out_dir = Path(out_dir)
    paths = []
    info = infos[len(infos) // 2]
    pred = next(p for p in predictions if p["sample_token"] == info["token"])
    keep = pred["scores"].numpy() >= SCORE_THR
    props = next((p for p in proposals or [] if p["sample_token"] == info["token"]), None)
    props = None if props is None else props["boxes"].numpy()[props["scores"].numpy() >= SCORE_THR]
    cv2.imwrite(str(out_dir / "cameras.png"), render_sample(root, info, pred["boxes"].numpy()[keep],
                                                            score_thr=SCORE_THR, proposal_boxes=props,
                                                            pred_label="DORT"))
    paths.append(out_dir / "cameras.png")
    tracks, _ = read_results(str(tracks_json))
    scene_end = max((i for i in infos if i["scene_token"] == info["scene_token"]), key=lambda i: i["timestamp"])
    # Every track the tracker output: its tracking_score ranks tracks for AMOTA (a score sum over
    # hits + track_score_hits, far below the detection scores), it is not a confidence to cut at.
    cv2.imwrite(str(out_dir / "tracks_bev.png"), render_scene(infos, scene_end, tracks, 0.0))
    paths.append(out_dir / "tracks_bev.png")
    all_infos = NuScenesDataset(root, version, "all", info_file=f"dort_infos_{version}.json").infos
    depth_bias_report(all_infos, out_dir / "depth_bias")
    paths.append(out_dir / "depth_bias" / "depth_bias.png")
    return paths


def evaluate_existing(config, checkpoint, root, version, work_dir, progress: bool = True) -> dict:
    """The demo's evaluation on an existing dataset (e.g. real nuScenes) with a trained checkpoint."""
    cfg = Config.fromfile(str(config))
    _set_root(cfg, root)
    for key in ("val_dataloader", "test_dataloader"):
        if key in cfg:
            cfg[key]["dataset"]["version"] = version
    cfg.work_dir = str(work_dir)
    Path(work_dir).mkdir(parents=True, exist_ok=True)
    res = evaluate_stage(cfg, checkpoint, work_dir, progress)
    rows = {Path(str(config)).stem: res["row"]}
    print(format_table(rows))
    paths = pictures(root, Path(work_dir), res["infos"], res["predictions"], Path(work_dir) / "tracks.json",
                     version)
    for p in paths:
        print(f"  {p}")
    return dict(rows=rows, pictures=paths)


def best_class_ap(metrics: dict) -> float:
    """The highest per-class AP (``AP/<class>``, mean over distance thresholds); 0 without any."""
    return max([float(v) for k, v in metrics.items() if k.startswith("AP/") and v == v] or [0.0])


def detector_is_usable(metrics: dict, min_ap: float = MIN_DETECTOR_AP) -> bool:
    """Whether a detector found anything: some class reaches ``min_ap``. Below it, every row
    built on the detector is noise, not a result."""
    return best_class_ap(metrics) >= min_ap


UNUSABLE = """
!! NOT A RESULT: the proposal detector found nothing (best class AP {best:.4f} < {min_ap}) after {iters}.
!! The table below is what an untrained model scores; it says nothing about DORT. Train longer, e.g.
!!   dort demo --detector-iters {more}
!! (or with a wall-clock budget: dort demo --budget-minutes 20), on a dataset of at least 10 scenes.
"""


def run_demo(root=DEFAULT_ROOT, work_dir="work_dirs/demo", detector_iters: int = DETECTOR_ITERS,
             dort_iters: int = DORT_ITERS, budget_minutes: float | None = None, scenes: int = 10,
             seed: int = 0, progress: bool = True, samples_per_scene: int = 20) -> dict:
    """The whole demo; returns the table rows, the picture paths and whether the detector was usable.

    Args:
        detector_iters, dort_iters: the stages' iteration counts (the default schedule: for a seed,
            the same table on every run).
        budget_minutes: when given, a wall-clock budget replaces the iteration counts: half for the
            detector, half for caching its outputs and the two DORT variants (the result then
            depends on the machine's load).
    """
    from dort_plugin.vis.report import StageLog, write_report
    start = time.time()
    stages = StageLog(Path(work_dir), dict(root=root, work_dir=work_dir, detector_iters=None if budget_minutes else
                                           detector_iters, dort_iters=None if budget_minutes else dort_iters,
                                           budget_minutes=budget_minutes, scenes=scenes, seed=seed,
                                           samples_per_scene=samples_per_scene))
    root = ensure_dataset(root, scenes, seed, samples_per_scene, progress)
    stages.done("synthetic dataset (generated if absent) and its info cache",
                f"dort synth --out {root} --scenes {scenes} --seed {seed} --samples-per-scene {samples_per_scene} "
                f"&& dort create-infos --root {root} --version {VERSION}")
    work = Path(work_dir)
    timed = budget_minutes is not None
    det_cfg = (detector_config(root, work / "detector", None, budget_minutes * 0.5) if timed
               else detector_config(root, work / "detector", detector_iters))
    plan = f"{budget_minutes * 0.5:.1f} min" if timed else f"{detector_iters} iterations"
    print(f"[demo] training the proposal detector (BEVDepth-style, 2 keyframes) for {plan}")
    det_ckpt = train_stage(det_cfg, seed, progress)
    stages.trained("train the proposal detector", det_cfg, seed)
    shutil.rmtree(detector_cache_dir(det_ckpt), ignore_errors=True)  # a new detector: its old outputs go
    rows, results = {}, {}
    print("[demo] evaluating the proposal detector")
    results["proposal detector"] = evaluate_stage(det_cfg, det_ckpt, work / "detector", progress)
    det_metrics = results["proposal detector"]["metrics"]
    usable = detector_is_usable(det_metrics)
    warning = "" if usable else UNUSABLE.format(
        best=best_class_ap(det_metrics),
        min_ap=MIN_DETECTOR_AP, iters=plan, more=max(2 * detector_iters, DETECTOR_ITERS))
    if warning:
        print(warning)
    stages.evaluated("evaluate the proposal detector", det_cfg, det_ckpt)
    print("[demo] caching the frozen detector's frustum and proposals for DORT's training set")
    cache_s = fill_detector_cache(dort_config(det_cfg, det_ckpt, "pred", work / "dort_cache_fill", 1), progress)
    stages.done("cache the detector's outputs on DORT's training set", "dort_plugin.demo.fill_detector_cache (Python)")
    # With a budget: what is left of its second half, in equal shares for the two variants.
    dort_minutes = max(budget_minutes * 0.5 - cache_s / 60, budget_minutes * 0.1) / 2 if timed else None
    for motion in ("static", "pred"):
        name = f"DORT ({motion} motion)"
        work_m = work / f"dort_{motion}"
        cfg = (dort_config(det_cfg, det_ckpt, motion, work_m, None, dort_minutes) if timed
               else dort_config(det_cfg, det_ckpt, motion, work_m, dort_iters))
        print(f"[demo] training {name} for {f'{dort_minutes:.1f} min' if timed else f'{dort_iters} iterations'}")
        ckpt = train_stage(cfg, seed, progress)
        stages.trained(f"train {name}", cfg, seed)
        print(f"[demo] evaluating {name}")
        results[name] = evaluate_stage(cfg, ckpt, work_m, progress)
        stages.evaluated(f"evaluate {name}", cfg, ckpt)
    rows = {k: v["row"] for k, v in results.items()}
    final = results["DORT (pred motion)"]
    paths = pictures(root, work, final["infos"], final["predictions"], work / "dort_pred" / "tracks.json",
                     proposals=results["proposal detector"]["predictions"])
    stages.done("pictures")
    atomic_write_json(work / "table.json", rows, indent=2)
    report = write_report(work, rows, paths, stages, warning=warning)
    print()
    print(warning + format_table(rows) if warning else format_table(rows))
    print(f"\n(mATE_moving: translation error over ground-truth objects faster than {MOVING_SPEED} m/s)")
    if timed:
        print(f"(trained for a wall-clock budget of {budget_minutes:g} min: the table depends on the machine's "
              "load; the default iteration schedule does not)")
    print("pictures:")
    for p in paths:
        print(f"  {p}")
    print(f"  {report} (the table, pictures, training curves and stages on one page)")
    print(f"[demo] finished in {(time.time() - start) / 60:.1f} min")
    return dict(rows=rows, pictures=paths, report=report, usable=usable)
