"""nuScenes tracking metrics (``tracking_nips_2019``), vectorised, equal to devkit 1.2.0.

The devkit builds per-scene tracks (``create_tracks``), then for each class computes 40 score
thresholds from a first matching pass and re-runs the CLEAR-MOT matching of py-motmetrics 1.4.0
for every threshold, frame by frame, through pandas. Here a frame's matching is decomposed: a
ground truth and a prediction that are each other's only candidate within 2 m are always paired,
whatever the tracker state, so they are matched for all frames at once with numpy; only the
frames with contested candidates run the motmetrics rules (keep the previous pairing, then the
minimum-cost assignment) in Python, reading the pairing state from the earlier matches. Counts,
switches, fragmentations, mostly-tracked/lost, TID and LGD then follow from the match list.

Devkit quirks reproduced (each named where it is done): per-track mean score; track
interpolation whose weights are inverted (nuscenes-devkit issue #1141; ``interpolation="linear"``
gives the corrected weights); the interpolated score ``(1 - r) s + r s``; 40 recall thresholds
from 0.1, unreachable ones scored as the worst value (AMOTA 0, AMOTP 2); frames with neither
ground truth nor predictions skipped; the best-MOTA threshold for the traditional metrics.
"""
from __future__ import annotations

import warnings

import numpy as np
from scipy.optimize import linear_sum_assignment

from dort_plugin.datasets.classes import CLASSES, TRACKING_CLASSES
from dort_plugin.evaluation.table import BoxTable

# The devkit's tracking_nips_2019 configuration (names and colours only label its plots).
TRACKING_CONFIG = {
    "tracking_names": ["bicycle", "bus", "car", "motorcycle", "pedestrian", "trailer", "truck"],
    "pretty_tracking_names": {"bicycle": "Bicycle", "bus": "Bus", "car": "Car", "motorcycle": "Motorcycle",
                              "pedestrian": "Pedestrian", "trailer": "Trailer", "truck": "Truck"},
    "tracking_colors": {"bicycle": "C9", "bus": "C2", "car": "C0", "motorcycle": "C6", "pedestrian": "C5",
                        "trailer": "C3", "truck": "C1"},
    "class_range": {"car": 50, "truck": 50, "bus": 50, "trailer": 50, "pedestrian": 40,
                    "motorcycle": 40, "bicycle": 40},
    "dist_fcn": "center_distance",
    "dist_th_tp": 2.0,
    "min_recall": 0.1,
    "max_boxes_per_sample": 500,
    "metric_worst": {"amota": 0.0, "amotp": 2.0, "recall": 0.0, "motar": 0.0, "mota": 0.0,
                     "motp": 2.0, "mt": 0.0, "ml": -1.0, "faf": 500, "gt": -1, "tp": 0.0,
                     "fp": -1.0, "fn": -1.0, "ids": -1.0, "frag": -1.0, "tid": 20, "lgd": 20},
    "num_thresholds": 40,
}
# Metrics in the devkit's order (TRACKING_METRICS) and the per-threshold ones (MOT_METRIC_MAP).
TRACKING_METRICS = ("amota", "amotp", "recall", "motar", "gt", "mota", "motp", "mt", "ml", "faf",
                    "tp", "fp", "fn", "ids", "frag", "tid", "lgd")
THRESHOLD_METRICS = ("gt", "tp", "motar", "mota", "motp", "faf", "mt", "ml", "fp", "fn", "ids",
                     "frag", "recall", "tid", "lgd")
SUMMED_METRICS = ("mt", "ml", "tp", "fp", "fn", "ids", "frag")
AVERAGED_METRICS = {"amota": "motar", "amotp": "motp"}


# ---------------------------------------------------------------------------------------------
# Tracks: frames, per-track scores, interpolation (devkit's create_tracks).
# ---------------------------------------------------------------------------------------------

def frame_order(sample_scene: np.ndarray, sample_time: np.ndarray) -> np.ndarray:
    """Global frame index (S,) of each sample: scenes one after another, each in time order."""
    order = np.lexsort((sample_time, sample_scene))
    frame = np.empty(len(order), np.int64)
    frame[order] = np.arange(len(order))
    return frame


def build_tracks(table: BoxTable, frame_of_sample, frame_scene, frame_time, gt: bool,
                 interpolation: str = "devkit") -> dict:
    """The devkit's ``create_tracks``: per-track mean score, then hole filling.

    Args:
        table: filtered boxes; ``track`` must be set, unique per sample.
        frame_of_sample: (S,) frame index of each sample (see :func:`frame_order`).
        frame_scene: (F,) scene of each frame; frame_time: (F,) timestamps (µs).
        gt: ground truth (scores untouched) or predictions.
        interpolation: ``"devkit"`` (inverted weights, devkit issue #1141) or ``"linear"``.

    Returns:
        dict of arrays, one row per box (original and interpolated), sorted by frame and by the
        devkit's order inside a frame: ``frame``, ``track`` (scene-unique key), ``xy`` (N, 2),
        ``score``, ``label``.
    """
    if interpolation not in ("devkit", "linear"):
        raise ValueError(f"interpolation must be 'devkit' or 'linear', got {interpolation!r}")
    frame = frame_of_sample[table.sample]
    scene = frame_scene[frame]
    # Tracks are per scene in the devkit: key = (scene, tracking id).
    _, key = np.unique(np.stack([scene, table.track], 1), axis=0, return_inverse=True)
    key = key.reshape(-1)
    score = table.score.astype(np.float64)
    if not gt:
        # Devkit: every box takes the mean score of its track (before interpolation), np.mean of
        # the scores in time order: kept bit-exact (numpy's pairwise sum), since the thresholds
        # compare scores with `>=`.
        seq = np.lexsort((frame, key))
        bounds = np.flatnonzero(np.diff(key[seq])) + 1
        mean_of = np.zeros(key.max(initial=-1) + 1)
        if len(seq):
            mean_of[key[seq][np.r_[0, bounds]]] = [np.mean(c) for c in np.split(score[seq], bounds)]
        score = mean_of[key]
    # Devkit order inside a frame: the sample's boxes in order, then interpolated boxes by the
    # order in which their track first appeared in the scene.
    row = np.arange(len(table))
    by_time = np.lexsort((row, frame))
    first_seen = np.empty(key.max(initial=-1) + 1, np.int64)
    uniq, first = np.unique(key[by_time], return_index=True)
    first_seen[uniq] = first
    # Consecutive boxes of a track with missing frames in between.
    seq = np.lexsort((frame, key))
    k, f = key[seq], frame[seq]
    same = k[1:] == k[:-1]
    twice = np.flatnonzero(same & (f[1:] == f[:-1]))
    if len(twice):
        i = seq[twice[0]]
        raise ValueError(f"sample {table.tokens[table.sample[i]]}: field 'tracking_id' "
                         f"{table.track_names[table.track[i]]!r} appears twice")
    gap = np.where(same, f[1:] - f[:-1] - 1, 0)
    left, right = seq[:-1][gap > 0], seq[1:][gap > 0]
    n_new = gap[gap > 0]
    li, ri = np.repeat(left, n_new), np.repeat(right, n_new)
    step = np.arange(n_new.sum()) - np.repeat(np.cumsum(n_new) - n_new, n_new) + 1
    new_frame = frame[li] + step
    t, tl, tr = frame_time[new_frame], frame_time[frame[li]], frame_time[frame[ri]]
    if interpolation == "devkit":
        # Devkit quirk (#1141): the right box's weight is its distance in time, i.e. inverted.
        ratio = (tr - t).astype(np.float64) / (tr - tl)
    else:
        ratio = (t - tl).astype(np.float64) / (tr - tl)
    r = ratio[:, None]
    new_xy = (1.0 - r) * table.translation[li, :2] + r * table.translation[ri, :2]
    new_score = (1.0 - ratio) * score[li] + ratio * score[ri]
    out = {
        "frame": np.concatenate([frame, new_frame]),
        "track": np.concatenate([key, key[ri]]),
        "xy": np.concatenate([table.translation[:, :2], new_xy]),
        "score": np.concatenate([score, new_score]),
        "label": np.concatenate([table.label, table.label[ri]]),  # the right box's name
    }
    within = np.concatenate([row, len(row) + first_seen[key[ri]]])
    order = np.lexsort((within, out["frame"]))
    return {name: value[order] for name, value in out.items()}


# ---------------------------------------------------------------------------------------------
# Matching (py-motmetrics' MOTAccumulator.update as the devkit uses it).
# ---------------------------------------------------------------------------------------------

def _frame_pairs(gt_frame, gt_xy, pred_frame, pred_xy, dist_th):
    """Same-frame (gt, pred) pairs closer than ``dist_th`` (motmetrics' non-NaN distances).

    Rows of both inputs are sorted by frame. Returns ``(gt, pred, dist)`` sorted by frame, gt,
    pred.
    """
    n_frames = int(max(gt_frame.max(initial=-1), pred_frame.max(initial=-1))) + 1
    start = np.searchsorted(pred_frame, np.arange(n_frames))
    count = np.bincount(pred_frame, minlength=n_frames)
    per_gt = count[gt_frame]
    gt = np.repeat(np.arange(len(gt_frame)), per_gt)
    offset = np.arange(len(gt)) - np.repeat(np.cumsum(per_gt) - per_gt, per_gt)
    pred = start[gt_frame[gt]] + offset
    diff = gt_xy[gt] - pred_xy[pred]
    dist = np.sqrt(diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1])
    keep = dist < dist_th  # devkit: distances >= dist_th_tp are not associated
    return gt[keep], pred[keep], dist[keep]


def _assign(costs: np.ndarray):
    """motmetrics' scipy assignment: invalid (NaN) edges priced out, then dropped."""
    valid = np.isfinite(costs)
    if not valid.any():
        return [], []
    # Invalid edges cost more than any assignment with one valid edge more (motmetrics' rule),
    # so the solution has the most valid pairs, then the least total distance.
    big = 2 * min(costs.shape) * (np.abs(costs[valid]).max() + 1) + 1
    rows, cols = linear_sum_assignment(np.where(valid, costs, big))
    keep = valid[rows, cols]
    return rows[keep].tolist(), cols[keep].tolist()


def _match(gt_track, gt_frame, pred_track, pairs, active):
    """All matches of one class at one score threshold.

    Args:
        gt_track: (G,) object id per ground-truth row; gt_frame: (G,) frame per row.
        pred_track: (P,) hypothesis id per prediction row.
        pairs: ``(gt, pred, dist)`` from :func:`_frame_pairs`.
        active: (P,) bool, predictions at or above the threshold.

    Returns:
        ``(gt_rows, pred_rows, dist)`` of the matched pairs, sorted by (object, frame).
    """
    gi, pj, d = (a[active[pairs[1]]] for a in pairs)
    deg_g = np.bincount(gi, minlength=len(gt_track))
    deg_p = np.bincount(pj, minlength=len(pred_track))
    alone = (deg_g[gi] == 1) & (deg_p[pj] == 1)
    # Isolated pairs are matched whatever the state (step 1 or step 2 of motmetrics' update).
    m_g, m_p, m_d = [gi[alone]], [pj[alone]], [d[alone]]
    rest = np.flatnonzero(~alone)
    if len(rest):
        # Previous pairing of each object from the isolated matches: keys (object, frame).
        n_frames = int(gt_frame.max()) + 1
        iso_key = gt_track[gi[alone]] * n_frames + gt_frame[gi[alone]]
        iso_order = np.argsort(iso_key)
        iso_key, iso_hyp = iso_key[iso_order], pred_track[pj[alone]][iso_order]
        iso_frame = gt_frame[gi[alone]][iso_order]
        latest = {}  # object -> (frame, hypothesis) of contested matches so far
        frames = gt_frame[gi[rest]]
        bounds = np.flatnonzero(np.diff(frames)) + 1
        c_g, c_p, c_d = [], [], []
        for block in np.split(rest, bounds):
            f = int(gt_frame[gi[block[0]]])
            rows = np.unique(gi[block])              # frame order of the ground truth
            cols = np.unique(pj[block])
            costs = np.full((len(rows), len(cols)), np.nan)
            costs[np.searchsorted(rows, gi[block]), np.searchsorted(cols, pj[block])] = d[block]
            objs = gt_track[rows]
            hyps = pred_track[cols].tolist()
            # State m[o]: the hypothesis of the object's latest match before this frame.
            pos = np.searchsorted(iso_key, objs * n_frames + f) - 1
            prev = {}
            for i, (o, p) in enumerate(zip(objs.tolist(), pos.tolist())):
                cand = (iso_frame[p], iso_hyp[p]) if p >= 0 and iso_key[p] // n_frames == o else None
                late = latest.get(o)
                if late is not None and (cand is None or late[0] > cand[0]):
                    cand = late
                if cand is not None:
                    prev[i] = int(cand[1])
            row_used, col_used = np.zeros(len(rows), bool), np.zeros(len(cols), bool)
            found = []
            # Step 1: carry forward established pairings, objects in frame order.
            for i in range(len(rows)):
                h = prev.get(i)
                if h is None or h not in hyps:
                    continue
                j = hyps.index(h)
                if not col_used[j] and np.isfinite(costs[i, j]):
                    row_used[i] = col_used[j] = True
                    found.append((i, j))
            # Step 2: minimum-cost assignment of the rest.
            sub = costs.copy()
            sub[row_used, :] = np.nan
            sub[:, col_used] = np.nan
            for i, j in zip(*_assign(sub)):
                found.append((i, j))
            for i, j in found:
                c_g.append(rows[i])
                c_p.append(cols[j])
                c_d.append(costs[i, j])
                latest[int(objs[i])] = (f, hyps[j])
        m_g.append(np.asarray(c_g, np.int64))
        m_p.append(np.asarray(c_p, np.int64))
        m_d.append(np.asarray(c_d, np.float64))
    mg, mp, md = np.concatenate(m_g), np.concatenate(m_p), np.concatenate(m_d)
    order = np.lexsort((gt_frame[mg], gt_track[mg]))
    return mg[order], mp[order], md[order]


def _switches(gt_track, pred_track, mg, mp) -> np.ndarray:
    """SWITCH flags of matches sorted by (object, frame): the hypothesis changed (motmetrics)."""
    obj, hyp = gt_track[mg], pred_track[mp]
    switch = np.zeros(len(mg), bool)
    switch[1:] = (obj[1:] == obj[:-1]) & (hyp[1:] != hyp[:-1])
    return switch


# ---------------------------------------------------------------------------------------------
# Metrics of one threshold (the devkit's motmetrics host: CLEAR MOT + custom nuScenes metrics).
# ---------------------------------------------------------------------------------------------

def _threshold_metrics(gt, pred, pairs, active) -> dict:
    """Every per-threshold metric of one class (MOT_METRIC_MAP of the devkit)."""
    mg, mp, md = _match(gt["track"], gt["frame"], pred["track"], pairs, active)
    switch = _switches(gt["track"], pred["track"], mg, mp)
    n_gt, n_pred, n_det = len(gt["track"]), int(active.sum()), len(mg)
    ids = int(switch.sum())
    tp = n_det - ids
    fp, fn = n_pred - n_det, n_gt - n_det
    # Frames with neither ground truth nor predictions are skipped (not counted, no frame id).
    n_frames_total = int(max(gt["frame"].max(initial=-1), pred["frame"].max(initial=-1))) + 1
    live = np.zeros(n_frames_total, bool)
    live[gt["frame"]] = True
    live[pred["frame"][active]] = True
    frame_id = np.cumsum(live) - 1
    num_frames = int(live.sum())

    recall_m = tp / n_gt
    nominator = (fn + ids + fp) - (1 - recall_m) * n_gt
    denominator = recall_m * n_gt
    motar = np.nan if denominator == 0 else float(np.maximum(0, 1 - 1.0 * nominator / denominator))
    mota = float(np.maximum(0, 1. - (fn + ids + fp) / n_gt))
    motp = np.nan if n_det == 0 else float(md.sum() / n_det)

    # Per-object sequences, sorted by (object, frame).
    seq = np.lexsort((gt["frame"], gt["track"]))
    obj, fid = gt["track"][seq], frame_id[gt["frame"][seq]]
    matched = np.zeros(n_gt, bool)
    matched[mg] = True
    hit = matched[seq]
    starts = np.flatnonzero(np.r_[True, obj[1:] != obj[:-1]])
    seg = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(obj)]))
    freq = np.bincount(seg)
    tracked = np.bincount(seg, weights=hit)
    ratio = tracked / freq
    has_match = tracked > 0
    n_matched_obj = int(has_match.sum())
    # Fragmentations: tracked -> missed transitions before the object's last match.
    idx = np.arange(len(obj))
    last_hit = np.full(len(starts), -1)
    np.maximum.at(last_hit, seg[hit], idx[hit])
    drop = np.zeros(len(obj), bool)
    drop[1:] = (seg[1:] == seg[:-1]) & hit[:-1] & ~hit[1:]
    frag = int(np.sum(drop & (idx < last_hit[seg])))
    # TID: frames from the first appearance to the first match (0.5 s per frame).
    first_hit = np.full(len(starts), len(obj))
    np.minimum.at(first_hit, seg[hit], idx[hit])
    tid_frames = np.where(has_match, fid[np.minimum(first_hit, len(obj) - 1)] - fid[starts], 0)
    tid = np.nan if n_matched_obj == 0 else float(np.sum(tid_frames * 0.5)) / n_matched_obj
    # LGD: longest run of unmatched frame ids between the object's first and last frame.
    # Running "frame id of the latest match" per object; segments are kept apart by an offset.
    base = seg * (int(fid.max(initial=0)) + 2)
    marks = np.where(hit, base + fid + 1, -1)
    marks[starts] = np.maximum(marks[starts], base[starts] + fid[starts])  # none yet: first id - 1
    prev_hit = np.maximum.accumulate(marks) - base - 1
    run = np.where(hit, 0, fid - prev_hit)
    gap = np.zeros(len(starts), np.int64)
    np.maximum.at(gap, seg, run)
    gap = np.where(has_match, gap, 0)
    lgd = np.nan if n_matched_obj == 0 else float(np.sum(gap * 0.5)) / n_matched_obj
    return {
        "gt": n_gt, "tp": tp, "motar": motar, "mota": mota, "motp": motp,
        "faf": fp / num_frames * 100, "mt": int(np.sum(ratio >= 0.8)), "ml": int(np.sum(ratio < 0.2)),
        "fp": fp, "fn": fn, "ids": ids, "frag": frag, "recall": n_det / n_gt, "tid": tid, "lgd": lgd,
        "_match_scores": pred["score"][mp[~switch]],
    }



# ---------------------------------------------------------------------------------------------
# Thresholds, per-class curves and the summary (devkit's TrackingEvaluation and TrackingEval).
# ---------------------------------------------------------------------------------------------

def compute_thresholds(match_scores: np.ndarray, gt_count: int, cfg: dict = TRACKING_CONFIG):
    """Score thresholds at the hypothetical recalls (devkit's ``compute_thresholds``).

    Returns:
        ``(thresholds, recalls)`` lists of ``num_thresholds`` values, ascending thresholds
        (descending recall); unreachable recalls have a NaN threshold.
    """
    n = cfg["num_thresholds"]
    if len(match_scores) == 0:
        return [np.nan] * n, [np.nan] * n
    scores = np.sort(np.asarray(match_scores, np.float64))[::-1]
    rec = np.arange(1, len(scores) + 1) / gt_count
    rec_interp = np.linspace(cfg["min_recall"], 1, n).round(12)
    thresholds = np.interp(rec_interp, rec, scores, right=0)
    thresholds[rec_interp > np.max(rec)] = np.nan
    return thresholds.tolist()[::-1], rec_interp.tolist()[::-1]


def _worst_curves(cfg, gt_count, gt_tracks) -> dict:
    """Curves when no recall threshold is reached (devkit's fallback values)."""
    out = {}
    for name in THRESHOLD_METRICS:
        worst = cfg["metric_worst"][name]
        if worst == -1:
            worst = {"ml": gt_tracks, "gt": gt_count, "fn": gt_count}.get(name, np.nan)
        out[name] = np.full(cfg["num_thresholds"], float(worst))
    return out


def accumulate_class(gt: dict, pred: dict, cfg: dict = TRACKING_CONFIG) -> dict:
    """Per-threshold metric curves of one class (devkit's ``TrackingEvaluation.accumulate``).

    Args:
        gt, pred: the class's rows of :func:`build_tracks` output.

    Returns:
        ``{'confidence', 'recall_hypo', <THRESHOLD_METRICS>}`` -> (num_thresholds,) arrays, or
        an empty dict when the class has no ground truth (its metrics are then NaN).
    """
    n = cfg["num_thresholds"]
    gt_count = len(gt["track"])
    if gt_count == 0:
        return {}
    pairs = _frame_pairs(gt["frame"], gt["xy"], pred["frame"], pred["xy"], cfg["dist_th_tp"])
    everything = np.ones(len(pred["track"]), bool)
    first = _threshold_metrics(gt, pred, pairs, everything)
    thresholds, recalls = compute_thresholds(first["_match_scores"], gt_count, cfg)
    curves = {"confidence": np.array(thresholds), "recall_hypo": np.array(recalls)}
    valid = [t for t in thresholds if not np.isnan(t)]
    if not valid:
        curves.update(_worst_curves(cfg, gt_count, len(np.unique(gt["track"]))))
        return curves
    values = {name: np.full(n, np.nan) for name in THRESHOLD_METRICS}
    # Each distinct threshold is evaluated once and its values repeated (devkit).
    for t in np.unique(valid):
        result = _threshold_metrics(gt, pred, pairs, pred["score"] >= t)
        where = np.asarray(thresholds) == t
        for name in THRESHOLD_METRICS:
            values[name][where] = result[name]
    curves.update(values)
    return curves


def summarize(curves: dict, cfg: dict = TRACKING_CONFIG) -> dict:
    """The devkit's ``TrackingMetrics.serialize()`` numbers from per-class curves.

    Returns:
        ``{'label_metrics': {metric: {class: value}}, <metric>: overall value}`` with the
        devkit's metric names; NaN where a class has no ground truth.
    """
    label = {name: {c: np.nan for c in TRACKING_CLASSES} for name in TRACKING_METRICS}
    for class_name in TRACKING_CLASSES:
        md = curves.get(class_name) or {}
        if not md:
            continue
        if not np.all(np.isnan(md["mota"])):
            best = int(np.nanargmax(md["mota"]))  # best MOTA, first (highest recall) on ties
            for name in THRESHOLD_METRICS:
                label[name][class_name] = float(md[name][best])
        for name, source in AVERAGED_METRICS.items():
            values = np.array(md[source], np.float64)
            if np.all(np.isnan(values)):
                continue
            values[np.isnan(values)] = cfg["metric_worst"][name]  # unreached recalls: worst value
            label[name][class_name] = float(np.nanmean(values))
    out = {"label_metrics": label}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN metric: NaN, as the devkit
        for name in TRACKING_METRICS:
            data = list(label[name].values())
            out[name] = float(np.nansum(data)) if name in SUMMED_METRICS else float(np.nanmean(data))
    return out


def evaluate_tracking(gt: BoxTable, pred: BoxTable, sample_scene, sample_time,
                      cfg: dict = TRACKING_CONFIG, interpolation: str = "devkit",
                      return_curves: bool = False):
    """Tracking metrics of filtered boxes (devkit's ``TrackingEval.evaluate``).

    Args:
        gt: ground truth after :func:`~dort_plugin.evaluation.table.filter_boxes` with the
            tracking class ranges, ``track`` = instance.
        pred: predictions after the same filter, ``track`` = tracking id (unique per sample).
        sample_scene: (S,) scene index of each of ``gt.tokens``; every sample of an evaluated
            scene must be among the tokens.
        sample_time: (S,) timestamps in µs.
        cfg: a tracking configuration (the devkit's JSON keys).
        interpolation: ``"devkit"`` (default, reproduces devkit issue #1141) or ``"linear"``.
        return_curves: also return the per-class curves.

    Returns:
        The :func:`summarize` dict (and ``{class: curves}``).
    """
    sample_scene = np.asarray(sample_scene, np.int64)
    sample_time = np.asarray(sample_time, np.int64)
    frame_of_sample = frame_order(sample_scene, sample_time)
    frame_scene = np.empty(len(frame_of_sample), np.int64)
    frame_time = np.empty(len(frame_of_sample), np.int64)
    frame_scene[frame_of_sample], frame_time[frame_of_sample] = sample_scene, sample_time
    tracks = {kind: build_tracks(table, frame_of_sample, frame_scene, frame_time, kind == "gt", interpolation)
              for kind, table in (("gt", gt), ("pred", pred))}
    curves = {}
    for class_name in TRACKING_CLASSES:
        label = CLASSES.index(class_name)
        rows = {kind: {k: v[t["label"] == label] for k, v in t.items()} for kind, t in tracks.items()}
        curves[class_name] = accumulate_class(rows["gt"], rows["pred"], cfg)
    summary = summarize(curves, cfg)
    return (summary, curves) if return_curves else summary


def format_tracking_summary(summary: dict) -> str:
    """The devkit's printed tracking results: per-class table, then the aggregated metrics."""
    def fmt(name, value):
        if np.isnan(value):
            return "%f" % value
        if name in ("amota", "amotp", "motar", "recall", "mota", "motp"):
            return "%.3f" % value
        return {"tid": "%.2f", "lgd": "%.2f", "faf": "%.1f"}.get(name, "%d") % value

    lines = ["Per-class results:", "\t\t" + "\t".join(m.upper() for m in TRACKING_METRICS)]
    for class_name in TRACKING_CLASSES:
        cells = [fmt(m, summary["label_metrics"][m][class_name]) for m in TRACKING_METRICS]
        lines.append(class_name[:7].ljust(8) + "".join("\t" + c for c in cells))
    lines += ["", "Aggregated results:"]
    lines += [f"{m.upper()}\t{fmt(m, summary[m])}" for m in TRACKING_METRICS]
    return "\n".join(lines)
