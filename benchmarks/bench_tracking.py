"""Tracking quality: the project's tracker against CenterPoint's and a SimpleTrack-style tracker.

Every tracker runs on the same detections of one split of the synthetic dataset and is scored
by the project's devkit-equal tracking metric (AMOTA, AMOTP, IDS, recall):

* NoisyGT ×1 / ×2: ``NoisyGTProposals`` with the noise of
  ``configs/noisy_gt/noisy_gt_synthetic.py``
  (×2: every noise term and rate doubled), the ground truth with at least one lidar or radar
  point, as ``dort test`` on that config gives. "error" scores fall with the box error (the
  detector's own); "flat" scores carry no information: every box, true or false, gets a score
  drawn uniformly from [0.05, 0.95].
* DORT: a detection result JSON of a trained DORT on the same split (``--dort-results``).

    OMP_NUM_THREADS=1 python benchmarks/bench_tracking.py --root data/synthetic --split val \
        [--dort-results work_dirs/demo/dort_pred/detections.json] [--seeds 0 1 2]
    python benchmarks/bench_tracking.py --smoke      # a tiny generated dataset, seconds

``--sweep`` (train split only) is how the tracker's defaults were chosen: coordinate descent from
the defaults over :data:`SWEEP_GRID`, objective the mean AMOTA of the NoisyGT sets.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from dort_plugin.datasets.classes import CAMERAS  # noqa: E402
from dort_plugin.evaluation.gt import load_split_infos  # noqa: E402
from dort_plugin.evaluation.metric import evaluate_tracking_table  # noqa: E402
from dort_plugin.evaluation.submission import (  # noqa: E402
    load_submission,
    predictions_to_table,
    table_to_reference_boxes,
)
from dort_plugin.models.detectors.noisy_gt import NoisyGTProposals  # noqa: E402
from dort_plugin.tracking import Tracker  # noqa: E402
from dort_plugin.tracking.baselines import CenterPointTracker, SimpleTrackTracker  # noqa: E402
from dort_plugin.tracking.offline import sample_order  # noqa: E402

VERSION = "v1.0-trainval"
# configs/noisy_gt/noisy_gt_synthetic.py's noise (×1); ×2 doubles every entry.
NOISE_X1 = dict(center_std=0.2, depth_std=0.5, depth_rel_std=0.05, size_std=0.05, yaw_std=0.1,
                velocity_std=0.5, drop_rate=0.1, false_rate=0.1)
FLAT_SCORE_RANGE = (0.05, 0.95)
# "ours + sigma" also reads each detection's standard deviation (``sigmas``): for NoisyGT the
# noise model's own (an oracle of what DORT's predicted uncertainty estimates); the others never
# see it.
TRACKERS = {
    "ours": lambda: Tracker(),
    "ours + sigma": lambda: Tracker(),
    "CenterPoint": lambda: CenterPointTracker(),
    "SimpleTrack": lambda: SimpleTrackTracker(),
}


# Candidate values per setting (``motion.*``: the Kalman filter's noises).
SWEEP_GRID = {
    "score_threshold": [0.1, 0.2, 0.3, 0.4],
    "low_score_threshold": [0.0, 0.05, 0.1],
    "mahalanobis_gate": [2.0, 3.0, 4.0, 6.0, 9.21, 13.8],
    "track_score_hits": [0.0, 1.0, 4.0, 12.0, 20.0, 40.0],
    "max_misses": [1, 2, 3, 4],
    "nms_iou_threshold": [0.05, 0.1, 0.2, 0.4],
    "motion.pos_std": [0.5, 0.8, 1.0],
    "motion.pos_rel_std": [0.0, 0.02, 0.03, 0.05],
    "motion.accel_std": [0.5, 1.5, 3.0],
    "motion.vel_std": [0.5, 1.0, 2.0],
}


def tracker_settings(flat: dict) -> dict:
    """``Tracker`` keyword arguments of flat settings (``motion.<noise>`` keys)."""
    out = {k: v for k, v in flat.items() if not k.startswith("motion.")}
    noises = {k[len("motion."):]: v for k, v in flat.items() if k.startswith("motion.")}
    out["motion"] = dict(type="ConstantVelocityKalman", **noises)
    return out


def sweep(infos, seeds, start: dict, grid=SWEEP_GRID, rounds: int = 1):
    """Coordinate descent of the mean NoisyGT AMOTA of ``Tracker`` settings; prints each step."""
    sets = detection_sets(infos, seeds)

    def objective(flat):
        make = lambda: Tracker(**tracker_settings(flat))  # noqa: E731
        return float(np.mean([score(infos, track(make(), infos, dets))["AMOTA"]
                              for per_seed in sets.values() for dets in per_seed]))

    best, best_value = dict(start), objective(start)
    print(f"start {best_value:.4f} {best}")
    for _ in range(rounds):
        for key, values in grid.items():
            for value in values:
                trial = dict(best, **{key: value})
                if (value == best.get(key)
                        or trial["low_score_threshold"] > trial["score_threshold"]):
                    continue
                value_of = objective(trial)
                print(f"{key}={value}: {value_of:.4f}", flush=True)
                if value_of > best_value + 1e-4:
                    best, best_value = trial, value_of
    print(f"best {best_value:.4f} {best}")
    return best


def noisy_gt_detections(infos, scale: float, scores: str, seed: int = 0) -> list:
    """NoisyGTProposals detections (prediction dicts, reference frame) of every sample.

    Args:
        infos: sample infos.
        scale: noise multiplier (1 or 2).
        scores: ``"error"`` (the detector's, falling with the error) or ``"flat"`` (uniform).
        seed: noise seed.
    """
    noise = {k: v * scale for k, v in NOISE_X1.items()}
    model = NoisyGTProposals(**noise, seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for info in infos:
        ann = info["ann"]
        has_points = (np.asarray(ann["num_lidar_pts"]) + np.asarray(ann["num_radar_pts"])) >= 1
        boxes = np.nan_to_num(np.asarray(ann["boxes"], np.float64)[has_points], nan=0.0)
        cam2ref = np.stack([np.asarray(info["cams"][c]["cam2ref"]) for c in CAMERAS])
        batch = dict(gt_boxes=[torch.as_tensor(boxes, dtype=torch.float32)],
                     gt_labels=[torch.as_tensor(np.asarray(ann["labels"])[has_points])],
                     metas=[dict(sample_token=info["token"])],
                     cam2ref=torch.as_tensor(cam2ref, dtype=torch.float32)[None, None])
        pred = {k: v.numpy() for k, v in model.predict(batch)[0].items()}
        # The BEV centre noise of each true box, isotropic: depth noise along the ray (about
        # horizontal) spread over the two axes plus the BEV noise; NaN for false boxes.
        gt = pred["gt_indices"]
        dist = np.linalg.norm(boxes[np.maximum(gt, 0), None, :3] - cam2ref[None, :, :3, 3],
                              axis=2).min(axis=1)
        depth = noise["depth_std"] + noise["depth_rel_std"] * dist
        sigmas = np.where(gt >= 0, np.sqrt(noise["center_std"] ** 2 + 0.5 * depth ** 2), np.nan)
        if scores == "flat":
            pred["scores"] = rng.uniform(*FLAT_SCORE_RANGE, len(pred["scores"]))
        out.append(dict(sample_token=info["token"], boxes=pred["boxes"].astype(np.float64),
                        scores=pred["scores"].astype(np.float64), labels=pred["labels"],
                        sigmas=sigmas))
    return out


def result_file_detections(infos, path) -> list:
    """The detections of a nuScenes detection JSON as prediction dicts (reference frame)."""
    table, _ = load_submission(path, [info["token"] for info in infos])
    out = []
    for i, info in enumerate(infos):
        rows = np.flatnonzero(table.sample == i)
        out.append(dict(sample_token=info["token"],
                        boxes=table_to_reference_boxes(table, rows, np.asarray(info["ego2global"])),
                        scores=table.score[rows].astype(np.float64), labels=table.label[rows]))
    return out


def track(tracker, infos, detections, sigmas: bool = False) -> list:
    """Tracked prediction dicts (with ``track_ids``) of the samples, scene by scene in time order;
    the detections' ``sigmas`` reach the tracker only with ``sigmas=True``."""
    tracker.reset()
    out = []
    for i in sample_order(infos):
        info = infos[i]
        det = {k: v for k, v in detections[i].items() if sigmas or k != "sigmas"}
        res = tracker.update(dict(det, scene_token=info["scene_token"],
                                  timestamp=int(info["timestamp"]),
                                  ego2global=np.asarray(info["ego2global"], np.float64)))
        out.append({k: res[k] for k in ("sample_token", "boxes", "scores", "labels", "track_ids")})
    return out


def score(infos, tracked) -> dict:
    """AMOTA, AMOTP, IDS and recall of tracked predictions."""
    s = evaluate_tracking_table(predictions_to_table(tracked, infos, tracking=True), infos)
    return {"AMOTA": s["amota"], "AMOTP": s["amotp"], "IDS": s["ids"], "recall": s["recall"]}


def detection_sets(infos, seeds, dort_results=None) -> dict:
    """``{set name: [detections per seed]}``."""
    sets = {}
    for scale in (1, 2):
        for scores in ("flat", "error"):
            sets[f"NoisyGT ×{scale}, {scores} scores"] = [
                noisy_gt_detections(infos, scale, scores, seed) for seed in seeds]
    if dort_results:
        sets["DORT"] = [result_file_detections(infos, dort_results)]
    return sets


def run(infos, seeds, trackers=TRACKERS, dort_results=None) -> list:
    """Rows ``(set, tracker, metrics averaged over the seeds)``."""
    rows = []
    for name, per_seed in detection_sets(infos, seeds, dort_results).items():
        for tracker_name, make in trackers.items():
            if tracker_name.endswith("sigma") and "sigmas" not in per_seed[0][0]:
                continue  # detections without uncertainty
            metrics = [score(infos, track(make(), infos, dets, tracker_name.endswith("sigma")))
                       for dets in per_seed]
            rows.append((name, tracker_name, {k: float(np.mean([m[k] for m in metrics]))
                                              for k in metrics[0]}))
    return rows


def format_rows(rows) -> str:
    lines = ["| detections | tracker | AMOTA | AMOTP (m) | IDS | recall |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name, tracker, m in rows:
        lines.append(f"| {name} | {tracker} | {m['AMOTA']:.3f} | {m['AMOTP']:.3f} | "
                     f"{m['IDS']:.1f} | {m['recall']:.3f} |")
    return "\n".join(lines)


def smoke_infos(tmp) -> list:
    """A tiny generated dataset (two scenes of four keyframes, tiny images)."""
    from dort_plugin.datasets.info_cache import create_infos
    from dort_plugin.datasets.synthetic import generate_synthetic_dataset
    generate_synthetic_dataset(tmp, num_scenes=2, samples_per_scene=4, image_size=(32, 18),
                               progress=False, version=VERSION)
    create_infos(tmp, VERSION)
    return load_split_infos(tmp, VERSION, "all")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", default="data/synthetic")
    parser.add_argument("--split", default="val")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--dort-results", help="detection JSON of a trained DORT on --split")
    parser.add_argument("--trackers", nargs="+", choices=sorted(TRACKERS), default=list(TRACKERS))
    parser.add_argument("--ours", default="{}",
                        help="JSON dict of Tracker settings for 'ours' (train split only)")
    parser.add_argument("--smoke", action="store_true", help="a tiny dataset, one seed")
    parser.add_argument("--sweep", action="store_true",
                        help="coordinate descent of the tracker's settings (train split only)")
    args = parser.parse_args()
    overrides = json.loads(args.ours)
    trackers = {name: (lambda: Tracker(**overrides)) if name.startswith("ours") else TRACKERS[name]
                for name in args.trackers}
    if args.smoke:
        with tempfile.TemporaryDirectory() as tmp:
            infos = smoke_infos(tmp)
            print(format_rows(run(infos, [0])))
        return
    infos = load_split_infos(args.root, VERSION, args.split)
    if args.sweep:
        if args.split != "train":
            parser.error("--sweep chooses settings: run it on --split train only")
        defaults = Tracker()
        start = dict(score_threshold=float(np.nanmax(defaults.score_thresholds)),
                     low_score_threshold=defaults.low_score_threshold,
                     mahalanobis_gate=defaults.mahalanobis_gate,
                     track_score_hits=defaults.track_score_hits,
                     max_misses=defaults.life_cycle.max_misses,
                     nms_iou_threshold=defaults.preprocess.nms_iou_threshold,
                     **{f"motion.{k}": float(getattr(defaults.motion, k))
                        for k in ("pos_std", "pos_rel_std", "accel_std", "vel_std")})
        sweep(infos, args.seeds, dict(start, **overrides))
        return
    print(f"{len(infos)} samples of split {args.split!r} of {args.root}; noise seeds {args.seeds}")
    print(format_rows(run(infos, args.seeds, trackers, args.dort_results)))


if __name__ == "__main__":
    main()
