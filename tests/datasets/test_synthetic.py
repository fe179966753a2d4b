"""The synthetic generator against the official nuScenes devkit and its own simulator.

The devkit is the oracle: it must load the data, count the same lidar points in each box, and
score the ground truth submitted as predictions perfectly.
"""
import json

import cv2
import numpy as np
import pytest

from dort_plugin.datasets.classes import CAMERAS, CATEGORY_TO_CLASS, CLASSES
from dort_plugin.datasets.synthetic import SceneSimulation, generate_synthetic_dataset, scene_names
from dort_plugin.datasets.synthetic.raycast import intersect_box
from dort_plugin.datasets.synthetic.tables import TABLE_NAMES, Tables
from dort_plugin.structures.boxes import transform_boxes
from dort_plugin.structures.transforms import invert_transform

nuscenes = pytest.importorskip("nuscenes.nuscenes")
from nuscenes.utils.data_classes import LidarPointCloud  # noqa: E402
from nuscenes.utils.geometry_utils import points_in_box  # noqa: E402
from pyquaternion import Quaternion  # noqa: E402

from tests.conftest import (  # noqa: E402
    SYNTHETIC_IMAGE_SIZE,
    SYNTHETIC_SAMPLES_PER_SCENE,
    SYNTHETIC_SCENES,
    SYNTHETIC_SEED,
    SYNTHETIC_VERSION,
)

MOVING_ATTRIBUTES = {"vehicle.moving", "cycle.with_rider", "pedestrian.moving"}


@pytest.fixture(scope="module")
def nusc(synthetic_root):
    return nuscenes.NuScenes(SYNTHETIC_VERSION, str(synthetic_root), verbose=False)


def _pose(record) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = Quaternion(record["rotation"]).rotation_matrix
    t[:3, 3] = record["translation"]
    return t


def _sensor2global(nusc, sd_token) -> np.ndarray:
    sd = nusc.get("sample_data", sd_token)
    return _pose(nusc.get("ego_pose", sd["ego_pose_token"])) @ _pose(
        nusc.get("calibrated_sensor", sd["calibrated_sensor_token"]))


def _attribute(nusc, ann) -> str:
    return nusc.get("attribute", ann["attribute_tokens"][0])["name"] if ann["attribute_tokens"] else ""


def test_devkit_loads_every_table_and_file(nusc, synthetic_root):
    assert len(nusc.scene) == SYNTHETIC_SCENES
    assert len(nusc.sample) == SYNTHETIC_SCENES * SYNTHETIC_SAMPLES_PER_SCENE
    assert sorted(p.stem for p in (synthetic_root / SYNTHETIC_VERSION).glob("*.json")) == sorted(TABLE_NAMES)
    for sample in nusc.sample:
        assert set(sample["data"]) == set(CAMERAS) | {"LIDAR_TOP"}
        for token in sample["data"].values():
            sd = nusc.get("sample_data", token)
            assert sd["is_key_frame"] and (synthetic_root / sd["filename"]).is_file()
            if sd["fileformat"] == "jpg":
                image = cv2.imread(str(synthetic_root / sd["filename"]))
                assert image.shape == (SYNTHETIC_IMAGE_SIZE[1], SYNTHETIC_IMAGE_SIZE[0], 3)
                assert (sd["width"], sd["height"]) == SYNTHETIC_IMAGE_SIZE
    for record in nusc.map:
        assert (synthetic_root / record["filename"]).is_file()
    # Every instance has a contiguous prev/next chain of nbr_annotations boxes.
    for instance in nusc.instance:
        ann = nusc.get("sample_annotation", instance["first_annotation_token"])
        count = 1
        while ann["next"]:
            nxt = nusc.get("sample_annotation", ann["next"])
            assert nxt["prev"] == ann["token"] and nxt["instance_token"] == instance["token"]
            assert nusc.get("sample", nxt["sample_token"])["prev"] == ann["sample_token"]
            ann, count = nxt, count + 1
        assert ann["token"] == instance["last_annotation_token"] and count == instance["nbr_annotations"] >= 2


def test_scene_names_follow_the_official_splits(nusc):
    splits = {name: split for name, split in scene_names(SYNTHETIC_VERSION, SYNTHETIC_SCENES)}
    assert sorted(splits) == sorted(s["name"] for s in nusc.scene)
    assert list(splits.values()).count("val") == 1
    from nuscenes.utils.splits import create_splits_scenes
    official = create_splits_scenes()
    assert all(name in official[split] for name, split in splits.items())
    assert [split for _, split in scene_names("v1.0-trainval", 10)].count("val") == 2
    assert [split for _, split in scene_names("v1.0-mini", 5)] == ["mini_train"] * 4 + ["mini_val"]
    with pytest.raises(ValueError, match="v1.0-test"):
        scene_names("v1.0-test", 2)


def test_every_scene_holds_all_ten_classes(nusc):
    for scene in nusc.scene:
        names = set()
        token = scene["first_sample_token"]
        while token:
            sample = nusc.get("sample", token)
            names |= {CATEGORY_TO_CLASS[nusc.get("sample_annotation", a)["category_name"]] for a in sample["anns"]}
            token = sample["next"]
        assert names == set(CLASSES), scene["name"]


def test_attributes_sizes_and_motion_are_consistent(nusc):
    moving_instances, sizes = {}, {name: [] for name in CLASSES}
    for ann in nusc.sample_annotation:
        name = CATEGORY_TO_CLASS[ann["category_name"]]
        attribute = _attribute(nusc, ann)
        assert (attribute == "") == (name in ("barrier", "traffic_cone")), ann["token"]
        speed = np.linalg.norm(nusc.box_velocity(ann["token"])[:2])
        moving = attribute in MOVING_ATTRIBUTES
        # Static boxes stand still; moving ones move at class-typical speeds (m/s).
        if moving:
            low, high = (0.7, 2.2) if name == "pedestrian" else (2.5, 17.0)
            assert low < speed < high, (name, speed)
        else:
            assert speed < 1e-6, (name, speed)
        moving_instances[ann["instance_token"]] = moving
        if ann["prev"] == "":
            sizes[name].append(ann["size"])
    share = np.mean(list(moving_instances.values()))
    assert 0.3 < share < 0.7
    for name, wlh in sizes.items():  # ±20% around the class size: a relative spread of ~11.5%
        spread = np.std(wlh, axis=0) / np.mean(wlh, axis=0)
        assert np.all(spread > 0.03) and np.all(spread < 0.2), (name, spread)


def test_ego_drives_on_the_map_at_several_metres_per_second(nusc):
    for scene in nusc.scene:
        log = nusc.get("log", scene["log_token"])
        mask = nusc.get("map", log["map_token"])["mask"]
        sample = nusc.get("sample", scene["first_sample_token"])
        poses = []
        while True:
            poses.append(nusc.get("ego_pose", nusc.get("sample_data", sample["data"]["LIDAR_TOP"])["ego_pose_token"]))
            if not sample["next"]:
                break
            sample = nusc.get("sample", sample["next"])
        xy = np.array([p["translation"][:2] for p in poses])
        assert mask.is_on_mask(xy[:, 0], xy[:, 1]).all()
        yaw = np.array([Quaternion(p["rotation"]).yaw_pitch_roll[0] for p in poses])
        for side in (-1, 1):  # 30 m to either side of the ego lies off the road
            off = xy + side * 30.0 * np.stack([-np.sin(yaw), np.cos(yaw)], 1)
            assert not mask.is_on_mask(off[:, 0], off[:, 1]).any()
        dt = np.diff([p["timestamp"] for p in poses]) / 1e6
        speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) / dt
        assert np.all(speed > 3.0) and np.all(speed < 14.0)
        assert np.all(np.abs(dt - 0.5) <= 0.011)


def test_num_lidar_pts_equals_the_devkit_count_in_the_box(nusc, synthetic_root):
    checked = 0
    for sample in nusc.sample:
        sd_token = sample["data"]["LIDAR_TOP"]
        cloud = LidarPointCloud.from_file(str(synthetic_root / nusc.get("sample_data", sd_token)["filename"]))
        cloud.transform(_sensor2global(nusc, sd_token))
        for token in sample["anns"]:
            box = nusc.get_box(token)
            counted = int(points_in_box(box, cloud.points[:3]).sum())
            assert counted == nusc.get("sample_annotation", token)["num_lidar_pts"], token
            checked += counted > 0
    assert checked > 100


def test_devkit_scores_the_ground_truth_at_map_and_nds_one(nusc, tmp_path):
    from nuscenes.eval.common.config import config_factory
    from nuscenes.eval.detection.evaluate import DetectionEval
    from nuscenes.eval.detection.utils import category_to_detection_name
    from nuscenes.utils.splits import create_splits_scenes

    val = set(create_splits_scenes()["val"])
    results = {}
    for sample in nusc.sample:
        if nusc.get("scene", sample["scene_token"])["name"] not in val:
            continue
        boxes = []
        for token in sample["anns"]:
            ann = nusc.get("sample_annotation", token)
            if ann["num_lidar_pts"] == 0:
                continue  # the devkit drops ground truth without points
            boxes.append({
                "sample_token": sample["token"], "translation": ann["translation"], "size": ann["size"],
                "rotation": ann["rotation"], "velocity": nusc.box_velocity(token)[:2].tolist(),
                "detection_name": category_to_detection_name(ann["category_name"]), "detection_score": 0.9,
                "attribute_name": _attribute(nusc, ann)})
        results[sample["token"]] = boxes
    assert len(results) == SYNTHETIC_SAMPLES_PER_SCENE
    path = tmp_path / "results.json"
    meta = {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False, "use_external": False}
    path.write_text(json.dumps({"meta": meta, "results": results}))
    evaluator = DetectionEval(nusc, config_factory("detection_cvpr_2019"), str(path), eval_set="val",
                              output_dir=str(tmp_path), verbose=False)
    metrics, _ = evaluator.evaluate()
    summary = metrics.serialize()
    assert set(summary["mean_dist_aps"]) == set(CLASSES)
    assert summary["mean_ap"] == pytest.approx(1.0, abs=1e-6)
    assert summary["nd_score"] == pytest.approx(1.0, abs=1e-6)


@pytest.fixture(scope="module")
def simulation():
    """The fixture dataset's val scene (index 3), rebuilt by the simulator."""
    return SceneSimulation(SYNTHETIC_SEED, SYNTHETIC_SCENES - 1, SYNTHETIC_SAMPLES_PER_SCENE, SYNTHETIC_IMAGE_SIZE)


def _depth_check(frame, intrinsic, points_cam, surface):
    """Rendered minus lidar depth for lidar points (camera frame, (3, N)) seen by a rendered frame.

    Inverse depth is linear in pixel coordinates on a plane, so interpolating it bilinearly between
    the four pixel centres around a point gives the exact rendered depth wherever those four pixels
    show one plane: one object id, and inverse depths with d00 + d11 = d01 + d10 (this excludes box
    edges and silhouettes). Only such points are returned.

    Args:
        surface: (N,) object id (-1: ground) each point lies on.

    Returns:
        diff: (M,) rendered minus lidar depth (m).
        same: (M,) whether the rendered pixels show the point's own object (or the ground).
    """
    h, w = frame.depth.shape
    z = points_cam[2]
    uv = (intrinsic @ points_cam)[:2] / np.where(z > 0, z, 1)
    x, y = uv[0] - 0.5, uv[1] - 0.5  # pixel-centre index coordinates
    inside = (z > 0.5) & (x >= 0) & (x < w - 1) & (y >= 0) & (y < h - 1)
    x, y, z, surface = x[inside], y[inside], z[inside], surface[inside]
    j, i = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - j, y - i
    corners = ((i, j), (i, j + 1), (i + 1, j), (i + 1, j + 1))
    ids = np.stack([frame.object_id[r, c] for r, c in corners])
    inv = np.stack([1.0 / frame.depth[r, c] for r, c in corners])  # 0 for the sky
    weights = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy])
    planar = np.abs(inv[0] + inv[3] - inv[1] - inv[2]) <= 1e-4 * inv.mean(0)
    one_plane = np.all(ids == ids[0], axis=0) & np.all(inv > 0, axis=0) & planar
    rendered = 1.0 / (weights * inv).sum(0)[one_plane]
    return rendered - z[one_plane], ids[0][one_plane] == surface[one_plane]


def test_written_data_is_what_the_simulator_sees(nusc, synthetic_root, simulation):
    scene = next(s for s in nusc.scene if s["name"] == scene_names(SYNTHETIC_VERSION, SYNTHETIC_SCENES)[-1][0])
    sample = nusc.get("sample", scene["first_sample_token"])
    for k in range(SYNTHETIC_SAMPLES_PER_SCENE):
        lidar_sd = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
        assert lidar_sd["timestamp"] == simulation.key_us[k]
        points = np.fromfile(synthetic_root / lidar_sd["filename"], dtype=np.float32).reshape(-1, 5)
        np.testing.assert_array_equal(points, simulation.key_sweeps[k].points)
        for channel in CAMERAS:
            sd = nusc.get("sample_data", sample["data"][channel])
            image = cv2.imread(str(synthetic_root / sd["filename"])).astype(float)
            error = np.abs(image - simulation.render(channel, sd["timestamp"]).image).mean()
            assert error < 5.0  # JPEG loss only
            # ... which is far below the change over 0.1 s of driving.
            assert np.abs(image - simulation.render(channel, sd["timestamp"] + 100_000).image).mean() > 2 * error
        sample = nusc.get("sample", sample["next"]) if sample["next"] else None
    assert sample is None


def test_annotated_velocity_is_the_simulated_one(nusc, simulation):
    """The devkit's velocity (centred difference over the neighbouring keyframes) matches the
    simulator's instantaneous velocity (constant speed along smooth curves)."""
    index = SYNTHETIC_SCENES - 1
    tokens = Tables(SYNTHETIC_SEED)
    compared = 0
    for k, obj in enumerate(simulation.world.objects):
        window = simulation.windows[k]
        if not window:
            continue
        ann_token = nusc.get("instance", tokens.token("instance", index, k))["first_annotation_token"]
        for j in window:
            ann = nusc.get("sample_annotation", ann_token)
            truth = simulation.boxes(simulation.key_us[j])[k]
            np.testing.assert_allclose(ann["translation"], truth[:3], atol=1e-9)
            devkit = nusc.box_velocity(ann_token)[:2]
            np.testing.assert_allclose(devkit, truth[7:9], atol=0.02 + 0.01 * np.linalg.norm(truth[7:9]))
            compared += obj.moving
            ann_token = ann["next"]
    assert compared > 50


def test_lidar_depth_matches_the_rendered_depth(nusc, synthetic_root, simulation):
    """z-buffer consistency: a lidar point seen by a camera lies on the surface rendered there, or
    behind a nearer one (the lidar sits higher than the cameras), never in front of it.

    (a) Cameras rendered at the lidar time: every point counts. (b) The written data, through the
    devkit's calibrations and each camera's own ego pose: points on static geometry count.
    """
    scene = next(s for s in nusc.scene if s["name"] == scene_names(SYNTHETIC_VERSION, SYNTHETIC_SCENES)[-1][0])
    sample = nusc.get("sample", nusc.get("sample", scene["first_sample_token"])["next"])
    k = 1
    sweep = simulation.key_sweeps[k]
    moving = np.array([o.moving for o in simulation.world.objects])
    static = (sweep.object_id < 0) | ~moving[np.maximum(sweep.object_id, 0)]
    lidar2global = _sensor2global(nusc, sample["data"]["LIDAR_TOP"])
    xyz = np.concatenate([sweep.points[:, :3].T.astype(float), np.ones((1, len(sweep.points)))])
    for mode in ("synchronous", "written"):
        diffs, same = [], []
        for channel in CAMERAS:
            sd = nusc.get("sample_data", sample["data"][channel])
            intrinsic = np.array(nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])["camera_intrinsic"])
            if mode == "synchronous":  # the camera at the lidar timestamp: one ego pose for both
                frame = simulation.render(channel, simulation.key_us[k])
                lidar2cam = np.linalg.inv(simulation.rig[channel].sensor2ego) @ simulation.rig["LIDAR_TOP"].sensor2ego
                keep = np.ones(len(sweep.points), bool)
            else:
                frame = simulation.render(channel, sd["timestamp"])
                lidar2cam = np.linalg.inv(_sensor2global(nusc, sd["token"])) @ lidar2global
                keep = static
            diff, own = _depth_check(frame, intrinsic, (lidar2cam @ xyz[:, keep])[:3], sweep.object_id[keep])
            diffs.append(diff)
            same.append(own)
        diff, same = np.concatenate(diffs), np.concatenate(same)
        assert len(diff) > 2000, mode
        # Box returns lie up to 2 cm inside their box (so that the devkit counts them in it).
        hit = np.abs(diff) < 0.025
        # The camera does not see behind a lidar return (but for sub-pixel slivers at box edges).
        assert np.mean(diff >= 0.025) < 0.005, mode
        assert np.mean(hit & same) > 0.85, mode  # mostly it sees the very same surface
        # Where it sees another surface, that one lies in front: the lidar sits higher than the
        # cameras and sees roofs and things behind cars.
        assert np.mean(diff[~same] < -0.025) > 0.95, mode


def test_boxes_cast_shadows_where_they_block_the_sun(simulation):
    """A ground pixel is darkened exactly when the ray from its ground point to the sun hits a box."""
    ts = simulation.key_us[3]
    pose, boxes = simulation.ego_pose(ts), simulation.boxes(ts)
    boxes_ego = transform_boxes(boxes, invert_transform(pose))
    sun = pose[:3, :3].T @ simulation.world.sun
    agree, total, shadowed = 0, 0, 0
    for renderer in simulation.cameras.values():
        frame = renderer.render(pose, boxes)
        mask = renderer.shadow_mask(boxes_ego, sun)
        ground = ((frame.object_id < 0) & np.isfinite(frame.depth)).reshape(-1)
        points = renderer.origin + frame.depth.reshape(-1)[ground, None] * renderer.rays[ground]
        blocked = np.zeros(len(points), bool)
        for box in boxes_ego:
            blocked |= intersect_box(points, np.broadcast_to(sun, points.shape), box[:3], box[6], box[3:6]).hit
        agree += np.sum(blocked == mask.reshape(-1)[ground])
        total, shadowed = total + len(points), shadowed + blocked.sum()
        # The shadow keeps the ambient light only.
        renderer.shadow_mask = lambda *args: np.zeros_like(mask)
        lit = renderer.render(pose, boxes).image.reshape(-1, 3)[ground].astype(float)
        del renderer.shadow_mask
        dark = frame.image.reshape(-1, 3)[ground].astype(float)
        in_shadow = mask.reshape(-1)[ground]
        assert np.all(dark[~in_shadow] == lit[~in_shadow])
        if in_shadow.any():
            assert dark[in_shadow].mean() < 0.8 * lit[in_shadow].mean()
    assert shadowed > 500
    assert agree / total > 0.999  # float32 ground points on a shadow edge may differ


def test_generation_is_deterministic_for_a_seed(tmp_path):
    def tables(root):
        return {name: (root / "v1.0-mini" / f"{name}.json").read_bytes() for name in TABLE_NAMES}

    kwargs = dict(num_scenes=1, samples_per_scene=2, image_size=(64, 48), version="v1.0-mini", progress=False)
    a = generate_synthetic_dataset(tmp_path / "a", seed=3, **kwargs)
    b = generate_synthetic_dataset(tmp_path / "b", seed=3, **kwargs)
    c = generate_synthetic_dataset(tmp_path / "c", seed=4, **kwargs)
    assert tables(a) == tables(b)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert all((a / f).read_bytes() == (b / f).read_bytes() for f in files)
    assert tables(a)["sample_annotation"] != tables(c)["sample_annotation"]


def test_sweeps_are_chained_between_keyframes(tmp_path):
    root = generate_synthetic_dataset(tmp_path, num_scenes=1, samples_per_scene=2, image_size=(64, 48),
                                      version="v1.0-mini", sweeps=True, progress=False)
    nusc = nuscenes.NuScenes("v1.0-mini", str(root), verbose=False)
    first, last = nusc.sample
    for channel, between in (("LIDAR_TOP", 9), ("CAM_FRONT", 5)):
        chain, token = [], first["data"][channel]
        while token:
            sd = nusc.get("sample_data", token)
            assert (root / sd["filename"]).is_file()
            chain.append(sd)
            token = sd["next"]
        assert [sd["is_key_frame"] for sd in chain] == [True] + [False] * between + [True]
        assert chain[-1]["token"] == last["data"][channel]
        assert all(sd["filename"].startswith("sweeps/") for sd in chain[1:-1])
        assert np.all(np.diff([sd["timestamp"] for sd in chain]) > 0)


def test_bad_arguments_are_refused(tmp_path):
    with pytest.raises(ValueError, match="samples_per_scene"):
        generate_synthetic_dataset(tmp_path, num_scenes=1, samples_per_scene=1, progress=False)
    with pytest.raises(ValueError, match="v1.0-test"):
        generate_synthetic_dataset(tmp_path, num_scenes=1, version="v1.0-test", progress=False)


def test_dort_synth_command(tmp_path):
    from dort_plugin.cli import main

    out = tmp_path / "data"
    args = ["synth", "--out", str(out), "--scenes", "1", "--seed", "2", "--samples-per-scene", "2",
            "--width", "64", "--height", "48", "--quiet"]
    assert main(args) == 0
    assert len(json.loads((out / "v1.0-trainval" / "sample.json").read_text())) == 2
    assert main(["synth", "--out", str(out), "--scenes", "0", "--quiet"]) == 1
