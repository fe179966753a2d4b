"""Reading the nuScenes v1.0 JSON tables into sample info dicts (no devkit at runtime).

The info layout is the one of ``docs/internals.md``. In memory, matrices and box arrays are
float64 numpy arrays, counts and labels int64 arrays, names and tokens lists of ``str``.

The reference frame of a sample is the ego frame at its key-frame LIDAR_TOP timestamp; every
camera goes to it through its own ego pose: cam -> ego(cam time) -> global -> ego(ref time).
Box velocities follow the devkit's ``NuScenes.box_velocity`` exactly: a centred difference of the
neighbouring annotations of the instance (a one-sided one at a track's end), timed by the
samples' timestamps, NaN when the instance has a single annotation or the neighbours are more
than 1.5 s apart (3 s for the centred difference). NaN velocities are kept in the boxes' ``vx,
vy`` columns; the other columns are always finite.

Values that are wrong rather than missing are rejected as they are read, naming the table file,
the record, the field and the sample: a non-finite number, a zero quaternion (a rotation or pose
that is no rotation), a camera intrinsic that is not ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` with
``fx, fy > 0`` (so always invertible), and an annotation size that is not positive.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dort_plugin.datasets.classes import CAMERAS, CATEGORY_TO_CLASS, CLASSES
from dort_plugin.structures.boxes import VX, VY, transform_boxes
from dort_plugin.structures.transforms import invert_transform, make_transform, quaternion_yaw

TABLES = ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor",
          "ego_pose", "scene", "sample", "sample_data", "sample_annotation")
LIDAR = "LIDAR_TOP"
MAX_VELOCITY_TIME_DIFF = 1.5  # seconds, the devkit's default for box_velocity
MIN_QUATERNION_NORM = 1e-6  # below it the normalisation of a quaternion is meaningless


class NuScenesDataError(ValueError):
    """Missing or malformed nuScenes input; the message names the file, table, field and sample."""


class NuScenesReader:
    """The JSON tables of one nuScenes version, and the info dicts of its key-frame samples.

    Args:
        root: dataset root (holds ``<version>/*.json``, ``samples/``, ``sweeps/``).
        version: version directory name, e.g. 'v1.0-trainval'.

    Raises:
        NuScenesDataError: the version directory or a table is missing or unreadable, or a
            record has no ``token``.
    """

    def __init__(self, root, version: str):
        self.root = Path(root)
        self.version = version
        self.table_dir = self.root / version
        if not self.table_dir.is_dir():
            raise NuScenesDataError(f"nuScenes tables not found: {self.table_dir} is not a directory")
        self._tables = {name: self._load_table(name) for name in TABLES}
        self._keyframe_data = {}  # sample token -> its key-frame sample_data records
        for sd in self._tables["sample_data"].values():
            if sd.get("is_key_frame"):
                self._keyframe_data.setdefault(sd.get("sample_token"), []).append(sd)
        self._sample_anns = {}  # sample token -> its annotations, in table order (as the devkit)
        for ann in self._tables["sample_annotation"].values():
            self._sample_anns.setdefault(ann.get("sample_token"), []).append(ann)

    def table_file(self, name: str) -> Path:
        """Path of table ``name``'s JSON file."""
        return self.table_dir / f"{name}.json"

    def _load_table(self, name: str) -> dict:
        path = self.table_file(name)
        if not path.is_file():
            raise NuScenesDataError(f"missing nuScenes table {name!r}: {path} does not exist")
        try:
            with open(path, encoding="utf-8") as f:
                records = json.load(f)
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise NuScenesDataError(f"table {name!r}: {path} is not valid JSON ({e})") from None
        except RecursionError:
            raise NuScenesDataError(f"table {name!r}: {path} is nested too deeply to be a table") from None
        if not isinstance(records, list):
            raise NuScenesDataError(f"table {name!r}: {path} must hold a JSON list of records")
        index = {}
        for i, record in enumerate(records):
            if not isinstance(record, dict) or "token" not in record:
                raise NuScenesDataError(f"table {name!r}: record {i} of {path} has no field 'token'")
            index[record["token"]] = record
        return index

    def get(self, table: str, token: str, sample_token: str) -> dict:
        """The record of ``table`` with ``token``, referenced while reading sample ``sample_token``."""
        try:
            return self._tables[table][token]
        except KeyError:
            raise NuScenesDataError(
                f"{self.table_file(table)}: no {table} record with token {token!r} "
                f"(needed by sample {sample_token})") from None

    def field(self, record: dict, key: str, table: str, sample_token: str):
        """``record[key]``, or an error naming the table file, the record, the field and the sample."""
        try:
            return record[key]
        except KeyError:
            raise NuScenesDataError(
                f"{self.table_file(table)}: {table} record {record['token']} has no field {key!r} "
                f"(needed by sample {sample_token})") from None

    def fields(self, record: dict, keys, table: str, sample_token: str) -> tuple:
        """Several fields (``keys``) of a record at once, with :meth:`field`'s errors."""
        return tuple(self.field(record, key, table, sample_token) for key in keys)

    def vector(self, record: dict, key: str, shape: tuple, table: str, sample_token: str) -> np.ndarray:
        """A numeric field as a float64 array of ``shape``, or an error naming the field."""
        value = self.field(record, key, table, sample_token)
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            array = None
        if array is None or array.shape != shape or _has_non_numbers(value):
            raise NuScenesDataError(
                f"{self.table_file(table)}: {table} record {record['token']} field {key!r} is {value!r}, "
                f"expected numbers of shape {shape} (sample {sample_token})")
        if not np.isfinite(array).all():
            self._invalid(record, key, table, sample_token, value, "is not finite")
        return array

    def _invalid(self, record: dict, key: str, table: str, sample_token: str, value, problem: str):
        raise NuScenesDataError(
            f"{self.table_file(table)}: {table} record {record['token']} field {key!r} {problem}: "
            f"{value!r} (sample {sample_token})")

    def rotation(self, record: dict, key: str, table: str, sample_token: str) -> np.ndarray:
        """A ``[w, x, y, z]`` quaternion field: finite and not (near) zero."""
        q = self.vector(record, key, (4,), table, sample_token)
        if np.linalg.norm(q) < MIN_QUATERNION_NORM:
            self._invalid(record, key, table, sample_token, q.tolist(), "is a zero quaternion")
        return q

    def pose(self, record: dict, table: str, sample_token: str) -> np.ndarray:
        """The 4x4 transform of a record's ``rotation`` and ``translation`` (a rigid motion)."""
        return make_transform(self.rotation(record, "rotation", table, sample_token),
                              self.vector(record, "translation", (3,), table, sample_token))

    def intrinsic(self, record: dict, sample_token: str) -> np.ndarray:
        """A camera's ``camera_intrinsic`` (3, 3): upper triangular, ``fx, fy > 0``, last row 0 0 1."""
        k = self.vector(record, "camera_intrinsic", (3, 3), "calibrated_sensor", sample_token)
        if not (k[0, 0] > 0 and k[1, 1] > 0 and k[1, 0] == 0 and (k[2] == (0, 0, 1)).all()):
            self._invalid(record, "camera_intrinsic", "calibrated_sensor", sample_token, k.tolist(),
                          "is not a camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 "
                          "(singular or malformed)")
        return k

    def sample_tokens(self, scene_names=None) -> list:
        """Key-frame sample tokens, in scene-table order and by time within a scene.

        Args:
            scene_names: keep only the samples of these scenes (``None``: all scenes).
        """
        scene_order = {token: i for i, token in enumerate(self._tables["scene"])}
        keyed = []
        for token, sample in self._tables["sample"].items():
            scene = self.get("scene", self.field(sample, "scene_token", "sample", token), token)
            if scene_names is not None and self.field(scene, "name", "scene", token) not in scene_names:
                continue
            keyed.append((scene_order[scene["token"]], self.field(sample, "timestamp", "sample", token), token))
        return [token for *_, token in sorted(keyed)]

    def read_infos(self, scene_names=None, skip_missing: bool = False, progress: bool = False):
        """Info dicts of the key-frame samples.

        Args:
            scene_names: keep only the samples of these scenes (``None``: all scenes).
            skip_missing: skip (and report) samples with missing files, records or fields instead
                of raising.
            progress: show a tqdm progress bar.

        Returns:
            ``(infos, skipped)``: the infos in :meth:`sample_tokens` order, and one
            ``{'token', 'reason'}`` dict per skipped sample.
        """
        infos, skipped = [], []
        for token in tqdm(self.sample_tokens(scene_names), desc="nuScenes infos", unit="sample",
                          disable=not progress):
            try:
                infos.append(self.build_info(token))
            except NuScenesDataError as e:
                if not skip_missing:
                    raise
                skipped.append({"token": token, "reason": str(e)})
        return infos, skipped

    def build_info(self, sample_token: str) -> dict:
        """The info dict of one key-frame sample (layout in ``docs/internals.md``)."""
        sample = self.get("sample", sample_token, sample_token)
        scene = self.get("scene", self.field(sample, "scene_token", "sample", sample_token), sample_token)
        channels = self._keyframe_channels(sample_token)
        lidar_sd = self._channel(channels, LIDAR, sample_token)
        ref2global = self._ego2global(lidar_sd, sample_token)
        global2ref = invert_transform(ref2global)
        lidar = self._sensor_data(lidar_sd, sample_token)
        cams = {}
        for cam in CAMERAS:
            sd = self._channel(channels, cam, sample_token)
            cams[cam] = self._camera(sd, global2ref, sample_token)
        return {
            "token": sample_token,
            "scene_token": scene["token"],
            "scene_name": self.field(scene, "name", "scene", sample_token),
            "timestamp": lidar["timestamp"],
            "prev": self.field(sample, "prev", "sample", sample_token),
            "next": self.field(sample, "next", "sample", sample_token),
            "ego2global": ref2global,
            "lidar": lidar,
            "cams": cams,
            "ann": self._annotations(sample_token, global2ref),
        }

    def _keyframe_channels(self, sample_token: str) -> dict:
        channels = {}
        for sd in self._keyframe_data.get(sample_token, []):
            calib = self.get("calibrated_sensor",
                             self.field(sd, "calibrated_sensor_token", "sample_data", sample_token), sample_token)
            sensor = self.get("sensor", self.field(calib, "sensor_token", "calibrated_sensor", sample_token),
                              sample_token)
            channels[self.field(sensor, "channel", "sensor", sample_token)] = sd
        return channels

    def _channel(self, channels: dict, channel: str, sample_token: str) -> dict:
        if channel not in channels:
            raise NuScenesDataError(
                f"{self.table_file('sample_data')}: sample {sample_token} has no key-frame sample_data "
                f"for channel {channel}")
        return channels[channel]

    def _ego2global(self, sd: dict, sample_token: str) -> np.ndarray:
        pose = self.get("ego_pose", self.field(sd, "ego_pose_token", "sample_data", sample_token), sample_token)
        return self.pose(pose, "ego_pose", sample_token)

    def _sensor_data(self, sd: dict, sample_token: str) -> dict:
        """Path, timestamp, token and sensor2ego of a sample_data record (its file must exist)."""
        path = self.field(sd, "filename", "sample_data", sample_token)
        if not (self.root / path).is_file():
            raise NuScenesDataError(
                f"missing file {self.root / path} (sample_data {sd['token']}, sample {sample_token})")
        calib = self.get("calibrated_sensor", sd["calibrated_sensor_token"], sample_token)
        return {
            "path": path,
            "timestamp": self.field(sd, "timestamp", "sample_data", sample_token),
            "sensor2ego": self.pose(calib, "calibrated_sensor", sample_token),
            "sample_data_token": sd["token"],
        }

    def _camera(self, sd: dict, global2ref: np.ndarray, sample_token: str) -> dict:
        cam = self._sensor_data(sd, sample_token)
        calib = self.get("calibrated_sensor", sd["calibrated_sensor_token"], sample_token)
        intrinsic = self.intrinsic(calib, sample_token)
        ego2global = self._ego2global(sd, sample_token)
        cam.update(
            width=self.field(sd, "width", "sample_data", sample_token),
            height=self.field(sd, "height", "sample_data", sample_token),
            intrinsic=intrinsic,
            ego2global=ego2global,
            cam2ref=global2ref @ ego2global @ cam["sensor2ego"],
        )
        return cam

    def _annotations(self, sample_token: str, global2ref: np.ndarray) -> dict:
        """Annotations of the detection classes as reference-frame boxes (see the module doc)."""
        rows, velocities, labels, names, attributes, instances, tokens = [], [], [], [], [], [], []
        num_lidar, num_radar, visibility = [], [], []
        for ann in self._sample_anns.get(sample_token, []):
            instance = self.get("instance", self.field(ann, "instance_token", "sample_annotation", sample_token),
                                sample_token)
            category = self.get("category", self.field(instance, "category_token", "instance", sample_token),
                                sample_token)
            name = CATEGORY_TO_CLASS.get(self.field(category, "name", "category", sample_token))
            if name is None:
                continue
            translation = self.vector(ann, "translation", (3,), "sample_annotation", sample_token)
            w, l, h = size = self.vector(ann, "size", (3,), "sample_annotation", sample_token)
            if not (size > 0).all():
                self._invalid(ann, "size", "sample_annotation", sample_token, size.tolist(),
                              "must be positive [w, l, h]")
            rotation = self.rotation(ann, "rotation", "sample_annotation", sample_token)
            lidar_pts, radar_pts, visibility_token = self.fields(
                ann, ("num_lidar_pts", "num_radar_pts", "visibility_token"), "sample_annotation", sample_token)
            rows.append([*translation, l, w, h, quaternion_yaw(rotation), 0.0, 0.0])
            velocities.append(self.annotation_velocity(ann["token"], sample_token))
            labels.append(CLASSES.index(name))
            names.append(name)
            attributes.append(self._attribute(ann, sample_token))
            instances.append(instance["token"])
            tokens.append(ann["token"])
            num_lidar.append(lidar_pts)
            num_radar.append(radar_pts)
            visibility.append(visibility_token)
        boxes = transform_boxes(np.asarray(rows, dtype=np.float64).reshape(-1, 9), global2ref)
        # The whole 3D global velocity is rotated (as the devkit rotates it), then its x, y are kept.
        boxes[:, VX:VY + 1] = (np.asarray(velocities, dtype=np.float64).reshape(-1, 3) @ global2ref[:3, :3].T)[:, :2]
        return {
            "boxes": boxes,
            "labels": np.asarray(labels, dtype=np.int64),
            "names": names,
            "attributes": attributes,
            "instance_tokens": instances,
            "tokens": tokens,
            "num_lidar_pts": np.asarray(num_lidar, dtype=np.int64),
            "num_radar_pts": np.asarray(num_radar, dtype=np.int64),
            "visibility": visibility,
        }

    def _attribute(self, ann: dict, sample_token: str) -> str:
        """The annotation's attribute name, '' if none (the devkit rejects more than one)."""
        attribute_tokens = self.field(ann, "attribute_tokens", "sample_annotation", sample_token)
        if len(attribute_tokens) > 1:
            raise NuScenesDataError(
                f"{self.table_file('sample_annotation')}: sample_annotation {ann['token']} field "
                f"'attribute_tokens' has {len(attribute_tokens)} attributes, at most 1 allowed "
                f"(sample {sample_token})")
        if not attribute_tokens:
            return ""
        return self.field(self.get("attribute", attribute_tokens[0], sample_token), "name", "attribute",
                          sample_token)

    def annotation_velocity(self, ann_token: str, sample_token: str,
                            max_time_diff: float = MAX_VELOCITY_TIME_DIFF) -> np.ndarray:
        """Global-frame velocity ``(3,)`` m/s of an annotation, as the devkit's ``box_velocity``.

        Args:
            ann_token: sample_annotation token.
            sample_token: the sample being read (for error messages).
            max_time_diff: seconds; neighbours further apart give NaN (twice this for the
                centred difference).
        """
        current = self.get("sample_annotation", ann_token, sample_token)
        prev_token = self.field(current, "prev", "sample_annotation", sample_token)
        next_token = self.field(current, "next", "sample_annotation", sample_token)
        if not prev_token and not next_token:
            return np.full(3, np.nan)
        first = self.get("sample_annotation", prev_token, sample_token) if prev_token else current
        last = self.get("sample_annotation", next_token, sample_token) if next_token else current
        # Seconds before the difference, as the devkit does (1e-6 * t loses ~1e-7 s at epoch
        # timestamps): the velocities then agree with the devkit's to the bit.
        time_last, time_first = (1e-6 * self._annotation_time(rec, sample_token) for rec in (last, first))
        time_diff = time_last - time_first
        if prev_token and next_token:
            max_time_diff *= 2
        if time_diff > max_time_diff:
            return np.full(3, np.nan)
        pos_first, pos_last = (self.vector(rec, "translation", (3,), "sample_annotation", sample_token)
                               for rec in (first, last))
        return (pos_last - pos_first) / time_diff

    def _annotation_time(self, ann: dict, sample_token: str) -> int:
        sample = self.get("sample", self.field(ann, "sample_token", "sample_annotation", sample_token),
                          sample_token)
        return self.field(sample, "timestamp", "sample", sample_token)


def _has_non_numbers(value) -> bool:
    """Whether a JSON value holds strings or booleans where numbers belong (numpy would convert them)."""
    if isinstance(value, (list, tuple)):
        return any(_has_non_numbers(v) for v in value)
    return isinstance(value, (bool, str)) or value is None
