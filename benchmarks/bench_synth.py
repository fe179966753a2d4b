"""Synthetic data generation: speed (samples/s) and what the data holds.

Generates a dataset into a temporary directory (or ``--out``), prints the generation speed, then
reads it back with the project's nuScenes reader and prints: objects and annotations per sample,
the share of moving objects and their speeds, the size spread within each class, and the depth
error of a two-keyframe BEV triangulation that assumes the object is static (DORT, Section 3.1):
metres for moving objects, ~0 for static ones. ``--frame`` also saves the six cameras of one
sample tiled, with the ground-truth boxes projected.

    OMP_NUM_THREADS=1 python benchmarks/bench_synth.py [--scenes 2] [--samples-per-scene 20] \\
        [--width 400 --height 224] [--frame synth_frame.png]

``--smoke`` generates 2 scenes of 3 samples at 192x112 and saves the frame picture into the
temporary directory, so the test suite keeps the benchmark running; its speed means nothing.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dort_plugin.datasets.classes import CAMERAS, CLASSES  # noqa: E402
from dort_plugin.datasets.nuscenes_reader import NuScenesReader  # noqa: E402
from dort_plugin.datasets.synthetic import generate_synthetic_dataset  # noqa: E402
from dort_plugin.vis.camera_tiles import draw_camera_tiles  # noqa: E402

MOVING_ATTRIBUTES = {"vehicle.moving", "cycle.with_rider", "pedestrian.moving"}
VERSION = "v1.0-trainval"


def static_triangulation_error(infos: list[dict]) -> dict[bool, list[float]]:
    """Depth error (m) of triangulating each object from the ego positions of two consecutive
    keyframes, assuming it did not move; keyed by whether the object moves."""
    by_token = {info["token"]: info for info in infos}
    errors = {True: [], False: []}
    for cur in infos:
        prev = by_token.get(cur["prev"])
        if prev is None:
            continue
        centres = {}
        for info in (prev, cur):
            ego2global = np.asarray(info["ego2global"])
            boxes = np.asarray(info["ann"]["boxes"]).reshape(-1, 9)
            xy = boxes[:, :3] @ ego2global[:3, :3].T + ego2global[:3, 3]
            centres[info["token"]] = dict(zip(info["ann"]["instance_tokens"], xy[:, :2]))
        e0, e1 = (np.asarray(i["ego2global"])[:2, 3] for i in (prev, cur))
        for token, attribute, c1 in zip(cur["ann"]["instance_tokens"], cur["ann"]["attributes"],
                                        centres[cur["token"]].values()):
            c0 = centres[prev["token"]].get(token)
            if c0 is None:
                continue
            d0, d1 = c0 - e0, c1 - e1
            # Intersection of the two viewing rays e0 + a d0 and e1 + b d1 (least squares).
            (a, b), *_ = np.linalg.lstsq(np.stack([d0, -d1], 1), e1 - e0, rcond=None)
            estimate = np.linalg.norm(e0 + a * d0 - e1)
            errors[attribute in MOVING_ATTRIBUTES].append(abs(estimate - np.linalg.norm(d1)))
    return errors


def report(root: Path) -> list[dict]:
    infos, _ = NuScenesReader(root, VERSION).read_infos()
    labels = np.concatenate([np.asarray(i["ann"]["labels"], int) for i in infos])
    boxes = np.concatenate([np.asarray(i["ann"]["boxes"]).reshape(-1, 9) for i in infos])
    attributes = np.concatenate([np.asarray(i["ann"]["attributes"], object) for i in infos])
    instances = np.concatenate([np.asarray(i["ann"]["instance_tokens"], object) for i in infos])
    moving = np.isin(attributes, list(MOVING_ATTRIBUTES))
    speed = np.linalg.norm(boxes[:, 7:9], axis=1)
    _, first = np.unique(instances, return_index=True)
    points = np.concatenate([np.asarray(i["ann"]["num_lidar_pts"]) for i in infos])
    print(f"{len(infos)} samples, {len(first)} objects, {len(boxes) / len(infos):.1f} annotations per sample, "
          f"{np.mean(points > 0):.0%} of them with lidar points (median {np.median(points[points > 0]):.0f})")
    print(f"moving: {moving[first].mean():.1%} of objects, {moving.mean():.1%} of annotations "
          f"(devkit-rule speed > 0.5 m/s: {np.mean(speed > 0.5):.1%})")
    print(f"{'class':22s} {'objects':>7s} {'moving':>7s} {'speed m/s (moving, median)':>27s} "
          f"{'size spread l/w/h':>18s}")
    for c, name in enumerate(CLASSES):
        sel = first[labels[first] == c]
        spread = boxes[sel, 3:6].std(0) / boxes[sel, 3:6].mean(0)
        moving_speed = speed[(labels == c) & moving]
        med = f"{np.median(moving_speed):.1f}" if len(moving_speed) else "-"
        print(f"{name:22s} {len(sel):7d} {moving[sel].mean():7.0%} {med:>27s} "
              f"{'/'.join(f'{v:.0%}' for v in spread):>18s}")
    errors = static_triangulation_error(infos)
    for is_moving, values in ((True, errors[True]), (False, errors[False])):
        v = np.asarray(values)
        if not len(v):  # e.g. one keyframe per scene, or no object of that kind
            print(f"static-assumption triangulation depth error, {'moving' if is_moving else 'static'} objects: "
                  "none seen in two consecutive keyframes")
            continue
        print(f"static-assumption triangulation depth error, {'moving' if is_moving else 'static'} objects: "
              f"median {np.median(v):.2f} m, 75th percentile {np.percentile(v, 75):.2f} m (n={len(v)})")
    return infos


def save_frame(root: Path, info: dict, path: Path) -> None:
    images = [cv2.imread(str(root / info["cams"][c]["path"])) for c in CAMERAS]
    cams = [{"intrinsic": np.asarray(info["cams"][c]["intrinsic"]), "cam2ref": np.asarray(info["cams"][c]["cam2ref"])}
            for c in CAMERAS]
    picture = draw_camera_tiles(images, cams, gt_boxes=np.asarray(info["ann"]["boxes"]).reshape(-1, 9), names=CAMERAS)
    cv2.imwrite(str(path), picture)
    print(f"saved {path} (sample {info['token']}, scene {info['scene_name']})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--samples-per-scene", type=int, default=20)
    parser.add_argument("--width", type=int, default=400)
    parser.add_argument("--height", type=int, default=224)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="dataset root (default: a temporary directory)")
    parser.add_argument("--frame", help="save the six cameras of one sample, tiled, to this picture")
    parser.add_argument("--smoke", action="store_true", help="a tiny dataset, to check that it runs")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.smoke:
            args.scenes, args.samples_per_scene, args.width, args.height = 2, 3, 192, 112
            args.frame = args.frame or str(Path(tmp) / "synth_frame.png")
        root = Path(args.out or tmp)
        start, start_cpu = time.perf_counter(), time.process_time()
        generate_synthetic_dataset(root, num_scenes=args.scenes, samples_per_scene=args.samples_per_scene,
                                   seed=args.seed, image_size=(args.width, args.height), progress=False)
        elapsed, cpu = time.perf_counter() - start, time.process_time() - start_cpu
        samples = args.scenes * args.samples_per_scene
        # CPU time is the figure to compare on a shared machine (one thread: OMP_NUM_THREADS=1).
        print(f"generated {args.scenes} scenes x {args.samples_per_scene} samples at {args.width}x{args.height} "
              f"(6 images + 1 lidar sweep each): {samples / cpu:.2f} samples/s of CPU time "
              f"({cpu:.1f} s), {samples / elapsed:.2f} samples/s wall ({elapsed:.1f} s)")
        infos = report(root)
        if args.frame:
            save_frame(root, infos[min(len(infos) // 2 + 3, len(infos) - 1)], Path(args.frame))


if __name__ == "__main__":
    main()
