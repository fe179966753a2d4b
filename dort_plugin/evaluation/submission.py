"""The nuScenes submission format: THE single conversion between our boxes and it.

Our predictions are reference-frame ``(N, 9)`` boxes ``x, y, z, l, w, h, yaw, vx, vy`` with
``scores``, ``labels`` and, after tracking, ``track_ids`` (``docs/internals.md``). A submission
record is global-frame: ``translation``, ``size = [w, l, h]``, ``rotation = [w, x, y, z]``
quaternion (yaw about +z), global ``velocity = [vx, vy]``, and for detection ``detection_name``,
``detection_score``, ``attribute_name``; for tracking ``tracking_id``, ``tracking_name``,
``tracking_score``. The file is ``{'meta': {...}, 'results': {sample_token: [record, ...]}}`` with
at most 500 boxes per sample (the highest scores are kept). Tracking records hold only the boxes
of the tracking classes that carry a track: a negative integer ``track_id`` (``TrackerHook``'s mark
of a box it did not use) is dropped, while detection records keep every box.
:func:`table_to_reference_boxes` is the inverse conversion (global table rows -> ``(N, 9)``).

Attribute names: ``attribute="default"`` gives every box its class's default attribute
(``classes.DEFAULT_ATTRIBUTE``); ``attribute="speed"`` chooses by speed as mmdet3d does: above
0.2 m/s vehicles are ``vehicle.moving`` and cycles ``cycle.with_rider``; below it pedestrians are
``pedestrian.standing`` and buses ``vehicle.stopped``; every other case keeps the default.

Reading a submission validates it (the devkit asserts instead) and returns a
:class:`~dort_plugin.evaluation.table.BoxTable` in the evaluation's index space; errors name the
file, the sample token, the box index and the field.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from dort_plugin.datasets.classes import ATTRIBUTES, CLASSES, DEFAULT_ATTRIBUTE, TRACKING_CLASSES
from dort_plugin.evaluation.table import BoxTable
from dort_plugin.structures.backend import to_numpy
from dort_plugin.structures.boxes import transform_boxes
from dort_plugin.structures.nms import canonical_order
from dort_plugin.structures.transforms import invert_transform, quaternion_yaw, yaw_to_quaternion
from dort_plugin.utils.io import atomic_write_json

MAX_BOXES_PER_SAMPLE = 500
# Bounds of a plausible box (metres, m/s): beyond them the geometry overflows downstream (drawing,
# projection) long before it could mean anything; the bounds are far above any real dataset's.
MAX_ABS_VALUE = {"translation": 1e6, "size": 1e3, "velocity": 1e3}
# m/s: the speed above which a predicted box gets a moving attribute (mmdet3d's attribute rule);
# not the demo's MOVING_SPEED (0.5 m/s), which selects moving ground truth for mATE_moving.
ATTRIBUTE_SPEED_THRESHOLD = 0.2
_VEHICLES = ("car", "construction_vehicle", "bus", "truck", "trailer")
_CYCLES = ("bicycle", "motorcycle")


class SubmissionError(ValueError):
    """A malformed submission or prediction; the message names the sample and the field."""


def default_meta() -> dict:
    """The ``meta`` block of a camera-only submission."""
    return {"use_camera": True, "use_lidar": False, "use_radar": False, "use_map": False,
            "use_external": False}


def attribute_names(names, velocity, mode: str = "default") -> list:
    """Attribute name per box (see the module doc for the two modes).

    Args:
        names: class names (N,).
        velocity: (N, 2) velocities (any frame: only the speed is used).
        mode: ``"default"`` or ``"speed"``.
    """
    if mode == "default":
        return [DEFAULT_ATTRIBUTE[n] for n in names]
    if mode != "speed":
        raise ValueError(f"attribute mode must be 'default' or 'speed', got {mode!r}")
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    out = []
    for name, s in zip(names, speed.tolist()):
        if s > ATTRIBUTE_SPEED_THRESHOLD and name in _VEHICLES:
            out.append("vehicle.moving")
        elif s > ATTRIBUTE_SPEED_THRESHOLD and name in _CYCLES:
            out.append("cycle.with_rider")
        elif s <= ATTRIBUTE_SPEED_THRESHOLD and name == "pedestrian":
            out.append("pedestrian.standing")
        elif s <= ATTRIBUTE_SPEED_THRESHOLD and name == "bus":
            out.append("vehicle.stopped")
        else:
            out.append(DEFAULT_ATTRIBUTE[name])
    return out


def boxes_to_global(boxes, ego2global) -> dict:
    """Reference-frame boxes (N, 9) as submission geometry (global frame).

    Returns:
        dict of float64 arrays: ``translation`` (N, 3), ``size`` (N, 3) ``[w, l, h]``,
        ``rotation`` (N, 4) ``[w, x, y, z]``, ``velocity`` (N, 2), ``yaw`` (N,).
    """
    boxes = to_numpy(boxes).astype(np.float64).reshape(-1, 9)
    g = transform_boxes(boxes, np.asarray(ego2global, np.float64))
    return {"translation": g[:, 0:3], "size": g[:, [4, 3, 5]], "rotation": yaw_to_quaternion(g[:, 6]),
            "velocity": g[:, 7:9], "yaw": g[:, 6]}


def table_to_reference_boxes(table: BoxTable, rows, ego2global) -> np.ndarray:
    """The inverse of :func:`boxes_to_global`: a :class:`BoxTable`'s global boxes as reference boxes.

    Args:
        table: boxes in the global frame (``size`` is ``[w, l, h]``, ``yaw`` the global yaw).
        rows: (K,) indices (or a mask) of the table's rows to convert.
        ego2global: (4, 4) reference frame -> global of the sample the rows belong to.

    Returns:
        (K, 9) float64 boxes ``x, y, z, l, w, h, yaw, vx, vy`` in the reference frame.
    """
    global_boxes = np.concatenate([table.translation[rows], table.size[rows][:, [1, 0, 2]],
                                   table.yaw[rows, None], table.velocity[rows]], axis=1)
    return transform_boxes(global_boxes, invert_transform(np.asarray(ego2global, np.float64)))


def _prediction_arrays(pred: dict, ego2global, tracking: bool, max_boxes: int) -> dict:
    """Validated, global-frame arrays of one prediction dict, highest scores first (for tracking,
    the predictions' ``track_scores`` where present, as the tracking submission writes them)."""
    token = pred.get("sample_token")
    if not isinstance(token, str) or not token:
        raise SubmissionError(f"prediction without a 'sample_token' (got {token!r})")
    boxes = to_numpy(pred["boxes"]).astype(np.float64).reshape(-1, 9)
    scores = to_numpy(pred["scores"]).astype(np.float64).reshape(-1)
    labels = to_numpy(pred["labels"]).astype(np.int64).reshape(-1)
    if not len(boxes) == len(scores) == len(labels):
        raise SubmissionError(f"sample {token}: boxes, scores and labels differ in length "
                              f"({len(boxes)}, {len(scores)}, {len(labels)})")
    for field, values in (("boxes", boxes), ("scores", scores)):
        finite = np.isfinite(values)
        bad = np.flatnonzero(~(finite.all(axis=1) if finite.ndim > 1 else finite))
        if len(bad):
            raise SubmissionError(f"sample {token}: field '{field}' of box {bad[0]} is not finite")
    if np.any(boxes[:, 3:6] <= 0):
        raise SubmissionError(f"sample {token}: field 'boxes' has a non-positive size")
    if np.any((labels < 0) | (labels >= len(CLASSES))):
        raise SubmissionError(f"sample {token}: field 'labels' has a class index outside 0..{len(CLASSES) - 1}")
    track_ids, det_scores = None, scores
    if tracking:
        if "track_ids" not in pred:
            raise SubmissionError(f"sample {token}: tracking needs the field 'track_ids'")
        raw_ids = to_numpy(pred["track_ids"]).reshape(-1)
        if len(raw_ids) != len(boxes):
            raise SubmissionError(f"sample {token}: field 'track_ids' differs in length from 'boxes'")
        track_ids = np.asarray([str(t) for t in raw_ids.tolist()], dtype=object)
        if "track_scores" in pred:  # the tracker's scores rank the tracks (the submission's tracking_score)
            scores = to_numpy(pred["track_scores"]).astype(np.float64).reshape(-1)
            if len(scores) != len(boxes) or not np.isfinite(scores).all():
                raise SubmissionError(f"sample {token}: field 'track_scores' must be finite, one per box")
        keep = np.isin(np.asarray(CLASSES)[labels], TRACKING_CLASSES)
        if raw_ids.dtype.kind in "iuf":  # a negative id marks a box the tracker did not use
            keep &= raw_ids >= 0
        boxes, scores, labels, track_ids = boxes[keep], scores[keep], labels[keep], track_ids[keep]
        det_scores = det_scores[keep]
        if len(set(track_ids.tolist())) != len(track_ids):
            raise SubmissionError(f"sample {token}: field 'track_ids' repeats an id")
    # Equal scores keep the tracker's canonical order (detection score descending, then x, y, z),
    # the order its tracking submission is written in, so both rank the boxes alike.
    first = canonical_order(boxes, det_scores) if tracking else np.arange(len(scores))
    order = first[np.argsort(-scores[first], kind="stable")][:max_boxes]
    out = {k: v[order] for k, v in boxes_to_global(boxes, ego2global).items()}
    out.update(token=token, scores=scores[order], labels=labels[order],
               track_ids=None if track_ids is None else track_ids[order])
    return out


def prediction_to_records(pred: dict, ego2global, tracking: bool = False,
                          attribute: str = "default", max_boxes: int = MAX_BOXES_PER_SAMPLE) -> list:
    """One sample's prediction dict as submission records (highest scores first).

    Args:
        pred: ``sample_token``, ``boxes (K, 9)``, ``scores (K,)``, ``labels (K,)`` and, for
            tracking, ``track_ids (K,)`` (tensors or arrays, reference frame).
        ego2global: (4, 4) reference frame -> global of the sample.
        tracking: write tracking records (boxes of non-tracking classes and boxes with a
            negative track id are dropped).
        attribute: attribute mode (detection only).
        max_boxes: keep at most this many boxes (the benchmark's limit is 500).
    """
    a = _prediction_arrays(pred, ego2global, tracking, max_boxes)
    names = [CLASSES[i] for i in a["labels"]]
    common = [{"sample_token": a["token"], "translation": t, "size": s, "rotation": r, "velocity": v}
              for t, s, r, v in zip(a["translation"].tolist(), a["size"].tolist(),
                                    a["rotation"].tolist(), a["velocity"].tolist())]
    if tracking:
        return [{**c, "tracking_id": tid, "tracking_name": n, "tracking_score": sc}
                for c, tid, n, sc in zip(common, a["track_ids"].tolist(), names, a["scores"].tolist())]
    attrs = attribute_names(names, a["velocity"], attribute)
    return [{**c, "detection_name": n, "detection_score": sc, "attribute_name": at}
            for c, n, sc, at in zip(common, names, a["scores"].tolist(), attrs)]


def _ego2global_by_token(predictions, infos) -> dict:
    ego2global = {info["token"]: info["ego2global"] for info in infos}
    for pred in predictions:
        if pred.get("sample_token") not in ego2global:
            raise SubmissionError(f"prediction for unknown sample token {pred.get('sample_token')!r} "
                                  "(field 'sample_token')")
    return ego2global


def predictions_to_submission(predictions, infos, tracking: bool = False, attribute: str = "default",
                              meta: dict | None = None) -> dict:
    """Prediction dicts of many samples as a submission (every info's sample is listed).

    Args:
        predictions: list of prediction dicts (with ``sample_token``).
        infos: the samples' info dicts (``token``, ``ego2global``).
    """
    ego2global = _ego2global_by_token(predictions, infos)
    results = {info["token"]: [] for info in infos}
    for pred in predictions:
        results[pred["sample_token"]] = prediction_to_records(pred, ego2global[pred["sample_token"]],
                                                              tracking, attribute)
    return {"meta": dict(meta or default_meta()), "results": results}


def predictions_to_table(predictions, infos, tracking: bool = False, attribute: str = "default") -> BoxTable:
    """Prediction dicts as the :class:`BoxTable` their submission would load to, without JSON.

    Same conversion, order, 500-box limit and attributes as :func:`predictions_to_submission`
    (the yaw is the box's global yaw, which the submission's quaternion encodes).
    """
    ego2global = _ego2global_by_token(predictions, infos)
    index = {info["token"]: i for i, info in enumerate(infos)}
    parts = [_prediction_arrays(p, ego2global[p["sample_token"]], tracking, MAX_BOXES_PER_SAMPLE)
             for p in predictions]
    if not parts:
        return BoxTable.empty(list(index))
    cols = {"sample": np.concatenate([np.full(len(a["scores"]), index[a["token"]]) for a in parts])}
    for key in ("translation", "size", "yaw", "velocity"):
        cols[key] = np.concatenate([a[key] for a in parts])
    cols["score"] = np.concatenate([a["scores"] for a in parts])
    cols["label"] = np.concatenate([a["labels"] for a in parts])
    track_names = []
    if tracking:
        ids = np.concatenate([a["track_ids"] for a in parts])
        track_names, cols["track"] = np.unique(ids, return_inverse=True)
        track_names = track_names.tolist()
    else:
        names = [CLASSES[i] for i in cols["label"]]
        attrs = attribute_names(names, cols["velocity"], attribute)
        cols["attribute"] = np.array([ATTRIBUTES.index(a) if a else -1 for a in attrs], np.int64)
    return BoxTable.from_columns(list(index), track_names, **cols)


def write_submission(path, submission: dict) -> Path:
    """Write a submission JSON (the devkit's result file) atomically: a failed write keeps the old file."""
    return atomic_write_json(path, submission)


def read_submission(path) -> dict:
    """Load a submission JSON, checking its top-level layout."""
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except (OSError, json.JSONDecodeError) as err:
        raise SubmissionError(f"{path}: cannot read the result file: {err}") from err
    except UnicodeDecodeError as err:
        raise SubmissionError(f"{path}: not a JSON text file (byte {err.start} is not UTF-8)") from None
    except RecursionError:
        raise SubmissionError(f"{path}: the JSON is nested too deeply to be a result file") from None
    if not isinstance(data, dict) or not isinstance(data.get("results"), dict):
        raise SubmissionError(f"{path}: field 'results' must be a dict of sample_token -> boxes")
    if not isinstance(data.get("meta"), dict):
        raise SubmissionError(f"{path}: field 'meta' must be a dict")
    return data


def _number(record, field, where) -> float:
    value = record.get(field)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SubmissionError(f"{where}: field '{field}' must be a finite number, got {value!r}")
    return float(value)


def _vector(record, field, n, where) -> list:
    value = record.get(field)
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise SubmissionError(f"{where}: field '{field}' must be a list of {n} numbers, got {value!r}")
    # Strings and booleans are refused, not converted: they mean a broken writer.
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
        raise SubmissionError(f"{where}: field '{field}' must hold numbers, got {value!r}")
    value = [float(v) for v in value]
    if not all(math.isfinite(v) for v in value):
        raise SubmissionError(f"{where}: field '{field}' is not finite: {value}")
    bound = MAX_ABS_VALUE.get(field)
    if bound is not None and max(abs(v) for v in value) > bound:
        raise SubmissionError(f"{where}: field '{field}' is out of range (|value| > {bound:g}): {value}")
    return value


def submission_to_table(results: dict, tokens, tracking: bool = False, source: str = "results",
                        max_boxes: int = MAX_BOXES_PER_SAMPLE) -> BoxTable:
    """Validated submission records as a :class:`BoxTable` over the evaluation's ``tokens``.

    Args:
        results: ``{sample_token: [record, ...]}``; tokens outside ``tokens`` are an error,
            missing tokens have no predictions.
        tokens: the evaluated sample tokens.
        tracking: tracking records (else detection records).
        source: the file name used in error messages.
    """
    index = {t: i for i, t in enumerate(tokens)}
    kind = "tracking" if tracking else "detection"
    valid_names = TRACKING_CLASSES if tracking else CLASSES
    cols = {k: [] for k in ("sample", "translation", "size", "rotation", "velocity", "label", "score",
                            "attribute", "track")}
    track_index = {}
    for token, records in results.items():
        if token not in index:
            raise SubmissionError(f"{source}: unknown sample token {token!r} (not in the evaluated split)")
        if not isinstance(records, list):
            raise SubmissionError(f"{source}: sample {token}: the boxes must be a list")
        if len(records) > max_boxes:
            raise SubmissionError(f"{source}: sample {token}: {len(records)} boxes, at most {max_boxes} allowed")
        seen_ids = set()
        for k, rec in enumerate(records):
            where = f"{source}: sample {token} box {k}"
            if not isinstance(rec, dict):
                raise SubmissionError(f"{where}: a box must be a dict")
            if rec.get("sample_token", token) != token:
                raise SubmissionError(f"{where}: field 'sample_token' is {rec.get('sample_token')!r}")
            name = rec.get(f"{kind}_name")
            if name not in valid_names:
                raise SubmissionError(f"{where}: field '{kind}_name' {name!r} is not one of {list(valid_names)}")
            score = _number(rec, f"{kind}_score", where)
            size = _vector(rec, "size", 3, where)
            if min(size) <= 0:
                raise SubmissionError(f"{where}: field 'size' must be positive, got {size}")
            cols["translation"].append(_vector(rec, "translation", 3, where))
            cols["size"].append(size)
            rotation = _vector(rec, "rotation", 4, where)
            if not any(rotation):
                raise SubmissionError(f"{where}: field 'rotation' is a zero quaternion")
            cols["rotation"].append(rotation)
            cols["velocity"].append(_vector(rec, "velocity", 2, where))
            cols["sample"].append(index[token])
            cols["label"].append(CLASSES.index(name))
            cols["score"].append(score)
            if tracking:
                tid = rec.get("tracking_id")
                if not isinstance(tid, (str, int)) or isinstance(tid, bool) or str(tid) in seen_ids:
                    raise SubmissionError(
                        f"{where}: field 'tracking_id' {tid!r} must be a string, unique in the sample")
                seen_ids.add(str(tid))
                cols["track"].append(track_index.setdefault(str(tid), len(track_index)))
                cols["attribute"].append(-1)
            else:
                attr = rec.get("attribute_name", "")
                if attr != "" and attr not in ATTRIBUTES:
                    raise SubmissionError(f"{where}: field 'attribute_name' {attr!r} is not a nuScenes attribute")
                cols["attribute"].append(ATTRIBUTES.index(attr) if attr else -1)
                cols["track"].append(-1)
    rotation = np.asarray(cols.pop("rotation"), np.float64).reshape(-1, 4)
    yaw = quaternion_yaw(rotation)  # normalised first, as pyquaternion does
    return BoxTable.from_columns(tokens, list(track_index), yaw=yaw, **{k: np.asarray(v) for k, v in cols.items()})


def load_submission(path, tokens, tracking: bool = False) -> tuple:
    """Read and validate a result file: ``(BoxTable, meta)``."""
    data = read_submission(path)
    return submission_to_table(data["results"], tokens, tracking, source=str(path)), data["meta"]
