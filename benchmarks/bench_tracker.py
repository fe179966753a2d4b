"""Tracker throughput: frames per second with 50 detections per frame, on one core.

A synthetic scene of objects of the tracked classes moving at constant velocity around an ego
vehicle that drives forward; every frame yields 50 detections (noisy true objects, a few
near-duplicates for NMS to remove and a few false positives). The tracker runs with its defaults
(both association stages, Mahalanobis gating). Target: >= 5000 frames/s. The time spent in the
pre-processing (score threshold and NMS) alone is printed too.

    OMP_NUM_THREADS=1 python benchmarks/bench_tracker.py [--frames 2000]
    python benchmarks/bench_tracker.py --smoke
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from dort_plugin.datasets.classes import (
    CLASSES,  # noqa: E402
    TRACKING_CLASSES,  # noqa: E402
)
from dort_plugin.structures.transforms import make_transform, yaw_to_quaternion  # noqa: E402
from dort_plugin.tracking import Tracker  # noqa: E402

TARGET_FPS = 5000.0


def make_frames(num_frames: int, num_dets: int = 50, seed: int = 0) -> list:
    """Detection frames of one long scene (0.5 s apart), reference-frame boxes."""
    rng = np.random.default_rng(seed)
    num_objects, num_dups = num_dets - 8, 4
    labels = rng.choice([CLASSES.index(c) for c in TRACKING_CLASSES], num_objects)
    pos = rng.uniform(-50, 50, (num_objects, 2))
    vel = rng.normal(0, 3, (num_objects, 2)) * (rng.random((num_objects, 1)) < 0.5)
    yaw = np.arctan2(vel[:, 1], vel[:, 0] + 1e-9)
    size = np.array([4.5, 1.9, 1.6]) * rng.uniform(0.8, 1.2, (num_objects, 1))
    frames = []
    for f in range(num_frames):
        t = 0.5 * f
        ego2global = make_transform(yaw_to_quaternion(0.02 * t), [8.0 * t, 0.0, 0.0])
        glob = pos + vel * t
        ref = (glob - ego2global[:2, 3]) @ ego2global[:2, :2]   # global -> reference, BEV
        vel_ref = vel @ ego2global[:2, :2]
        boxes = np.zeros((num_objects, 9))
        boxes[:, :2] = ref + rng.normal(0, 0.2, ref.shape)
        boxes[:, 2] = 0.8
        boxes[:, 3:6] = size
        boxes[:, 6] = yaw - 0.02 * t
        boxes[:, 7:9] = vel_ref + rng.normal(0, 0.3, vel_ref.shape)
        scores = rng.uniform(0.3, 1.0, num_objects)
        dup = rng.choice(num_objects, num_dups, replace=False)
        dup_boxes = boxes[dup] + rng.normal(0, 0.1, (num_dups, 9)) * [1, 1, 0, 0, 0, 0, 0, 0, 0]
        fp = np.zeros((num_dets - num_objects - num_dups, 9))
        fp[:, :2] = rng.uniform(-50, 50, (len(fp), 2))
        fp[:, 3:6] = [0.8, 0.8, 1.7]
        frames.append(dict(
            sample_token=f"s{f}", scene_token="scene", timestamp=int(t * 1e6),
            ego2global=ego2global,
            boxes=np.concatenate([boxes, dup_boxes, fp]),
            scores=np.concatenate([scores, scores[dup] * 0.9, rng.uniform(0.1, 0.5, len(fp))]),
            labels=np.concatenate([labels, labels[dup],
                                   np.full(len(fp), CLASSES.index("pedestrian"))])))
    return frames


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--smoke", action="store_true", help="100 frames")
    args = parser.parse_args()
    if args.smoke:
        args.frames = 100
    if hasattr(os, "sched_setaffinity"):  # one core, as the target says
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    frames = make_frames(args.frames)
    tracker = Tracker()
    for frame in frames[:20]:  # warm-up
        tracker.update(frame)
    tracker.reset()
    start, start_cpu = time.perf_counter(), time.process_time()
    for frame in frames:
        out = tracker.update(frame)
    elapsed, cpu = time.perf_counter() - start, time.process_time() - start_cpu
    start_pre = time.process_time()
    for frame in frames:
        tracker.preprocess(frame["boxes"], frame["scores"], frame["labels"])
    pre_cpu = time.process_time() - start_pre
    fps, cpu_fps = args.frames / elapsed, args.frames / cpu
    print(f"tracker: {args.frames} frames x {len(frames[0]['boxes'])} detections in "
          f"{elapsed:.3f} s wall, {cpu:.3f} s CPU")
    # CPU time is the fairer figure on a shared machine (wall time counts waiting for the core);
    # both slow down when other processes share the core's caches, so the load is printed too.
    print(f"load average (1 min): {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"frames/s (wall): {fps:.0f}  ratio to target {TARGET_FPS:.0f}: {fps / TARGET_FPS:.2f}")
    print(f"frames/s (CPU):  {cpu_fps:.0f}  ratio to target {TARGET_FPS:.0f}: "
          f"{cpu_fps / TARGET_FPS:.2f}")
    print(f"pre-processing (threshold, NMS) alone: {pre_cpu:.3f} s CPU, "
          f"{pre_cpu / cpu:.0%} of the tracker's time")
    print(f"live tracks at the end: {len(tracker.tracks)}, kept detections last frame: "
          f"{len(out['boxes'])}, highest track id: {tracker.tracks.ids.max()}")


if __name__ == "__main__":
    main()
