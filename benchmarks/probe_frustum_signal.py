"""Does a trained proposal detector's frustum hold what DORT's refinement needs? Three probes.

DORT refines a proposal from the local volume it samples from the detector's lifted frustum
(depth probability x context). That can only work when the volume says something about the
proposal's error. This script measures it on a nuScenes-layout dataset for a trained
BEVDepth-style checkpoint, with nothing trained:

1. **Depth at objects.** For every ground-truth box whose centre projects into a camera within
   the frustum's depth range, the
   frustum's depth distribution at that feature cell against the depth of the box's visible face
   (centre depth minus half its smaller horizontal extent): median |error| of the most likely bin
   and of the expected depth, the share within 1.5 m, the median peak probability, and the
   distribution's spread (its standard deviation) against the expected depth's error: a
   calibrated distribution has |error| / spread around 1 or below. ``--depth-temperatures`` repeats
   the spread and the calibration for the distribution DORT samples with
   ``roi_extractor.depth_temperature`` τ (docs/results.md, "Lever 14").
2. **Linear read-out of the error.** The current frame's local volume of each detector proposal
   matched to a ground truth (``DORT.assign_targets``), averaged over height and flattened, against the
   proposal's BEV centre error: a ridge regression fitted on the training split and scored on the
   val split (R^2 per axis and the mean BEV centre error before and after the read-out). An R^2 near
   zero means the volume carries no linearly readable trace of the error; RefineNet then has to
   find one the detector's own head missed.
3. **RefineNet fitted alone.** The config's (untrained) RefineNet fitted to the same matched
   proposals' centre errors from their current-frame cost volumes ``[V, V, 0]``, computed once, by
   200 Adam steps of 128 proposals, with an L1 loss and with the Laplacian loss at β = 0 (the
   paper's Eq. 8) and β = 1 (β-NLL): how far the head's architecture and loss get when examples are
   cheap, and which loss learns (docs/results.md, "What made the refinement learn").
4. **Temporal signal.** The same fit (L1, ``--temporal-steps`` steps, ``--seeds``) from the past
   frame's cost volume ``[V_0, V_-1, Δt]`` with the past volume sampled under each object motion
   (``static``: ego motion only; ``pred``: the proposal's velocity, as DORT's first iteration;
   ``gt``: the matched ground truth's) against the current frame's own ``[V_0, V_0, 0]``
   (``current_only``): val centre error over all and over moving (> 0.5 m/s) proposals, with the
   paired differences over seeds. It asks whether a past frame holds anything the current one
   lacks once the head is fitted long enough, and how much of it a warp by each motion keeps.
5. **Velocity signal.** Probe 4's fits with the velocity residual (the matched ground truth's
   velocity minus the proposal's, the head's velocity outputs) as the target: val velocity error
   (m/s) over all and over moving proposals. The current frame alone cannot know it; a past frame
   warped by a motion shows the object displaced by the velocity's error times Δt.

    python benchmarks/probe_frustum_signal.py --checkpoint work_dirs/demo/detector/latest.pth

A probe that has nothing to measure (no ground truth in the frustum's range, or no proposal matched
to a ground truth, as with an untrained detector) says so and is skipped. ``--smoke`` runs the
probes on a generated 2-scene dataset with an untrained detector in a temporary directory (2 train
batches, 1 val batch, 2 fitting steps, proposals matched within 100 m), so the test suite keeps the
script running; its figures mean nothing.
"""
from __future__ import annotations

import argparse
import copy
import json
import tempfile
from pathlib import Path

import torch

from dort_plugin import demo
from dort_plugin.engine.runner import Runner, move_to_device
from dort_plugin.models.roi_extractors.local_volume import temper_depth


def split_loader_config(cfg, split: str, root=None) -> dict:
    """``cfg``'s training loader (its pipeline loads the annotations) reading ``split`` in order,
    from the dataset at ``root`` if given (e.g. an extra set's val split, unseen in training).

    DORT trained on extra scenes reads a ``ConcatDataset``: its first part is the detector's own
    dataset, whose root holds the split asked for by default. A training pipeline that skips the
    images (its detector cache was complete) loads them again: the probed split is not in the cache."""
    dl = copy.deepcopy(cfg.train_dataloader)
    dl["dataset"] = demo.dataset_parts(dl["dataset"])[0]
    dl["dataset"]["split"] = split
    if root is not None:
        dl["dataset"]["root"] = str(root)
    dl["dataset"]["pipeline"] = [{k: v for k, v in step.items() if k != "with_images"}
                                 for step in dl["dataset"]["pipeline"]]
    dl["sampler"] = dict(type="DefaultSampler", shuffle=False)
    return dl


def batches(runner, cfg, split: str, limit: int, root=None):
    for i, batch in enumerate(runner.build_dataloader(split_loader_config(cfg, split, root), train=False)):
        if i >= limit:
            return
        yield move_to_device(batch, runner.device)


def depth_at_objects(model, batch, feats, temperatures=()) -> list:
    """(mode error, expected-depth error, peak probability, spread) per visible ground-truth box,
    then (expected-depth error, spread) of the distribution tempered by each of ``temperatures``."""
    fr = feats["dort_frustum"]
    depth = fr["frustum"]["depth"][:, :1]                     # current frame (B, 1, N, D, h, w)
    tempered = [temper_depth(depth, t)[:, 0] for t in temperatures]
    depth = depth[:, 0]
    dmin, dmax, step = fr["depth_bins"]
    centres = dmin + step * (torch.arange(depth.shape[2], dtype=depth.dtype) + 0.5)
    out = []
    for b, gt in enumerate(batch["gt_boxes"]):
        gt = gt.float()
        for n in range(depth.shape[1]):
            ref2cam = torch.linalg.inv(batch["cam2ref"][b, 0, n].float())
            K = (batch["ida"][b, 0, n] @ batch["intrinsics"][b, 0, n]).float()
            p = gt[:, :3] @ ref2cam[:3, :3].T + ref2cam[:3, 3]
            uvw = p @ K.T
            u = uvw[:, 0] / p[:, 2].clamp(min=1e-3) / fr["stride"]
            v = uvw[:, 1] / p[:, 2].clamp(min=1e-3) / fr["stride"]
            h, w = depth.shape[-2:]
            seen = (p[:, 2] > dmin) & (p[:, 2] < dmax) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
            for k in seen.nonzero().flatten().tolist():
                face = p[k, 2] - 0.5 * torch.minimum(gt[k, 3], gt[k, 4])
                row = []
                for i, d in enumerate([depth] + tempered):
                    prob = d[b, n, :, int(v[k]), int(u[k])]
                    mean = (prob * centres).sum()
                    spread = (prob * (centres - mean) ** 2).sum().sqrt()
                    row += ([float(centres[prob.argmax()] - face), float(mean - face), float(prob.max()),
                             float(spread)] if i == 0 else [float(mean - face), float(spread)])
                out.append(tuple(row))
    return out


def depth_calibration(err: torch.Tensor, spread: torch.Tensor) -> dict:
    """Median expected-depth |error| and spread (m), and the median of their ratio."""
    return dict(expected_error_median=float(err.abs().median()), spread_median=float(spread.median()),
                error_over_spread_median=float((err.abs() / spread.clamp(min=1e-6)).median()))


MOTIONS = ("static", "pred", "gt")


def matched_volumes(model, batch, feats) -> dict:
    """Matched proposals' BEV volumes (averaged over height) and BEV centre errors.

    Returns:
        ``current`` (M, C, Y, X), the current frame's volume; ``past`` {motion: (M, C, Y, X)}, the
        first past frame's volume sampled under each of ``MOTIONS`` (absent with one frame);
        ``dt`` (M,) its time offset (s); ``error`` (M, 2) the centre error; ``velocity_error``
        (M, 2) the velocity error (NaN where the ground truth has none); ``speed`` (M,) the
        matched ground truth's speed (m/s).
    """
    props = model.get_proposals(batch, feats, training=False)
    boxes, labels, batch_idx, _ = model.select_proposals(props)
    targets, matched = model.assign_targets(boxes, labels, batch_idx, batch)
    fr = feats["dort_frustum"]
    extractor, own_motion = model.roi_extractor, model.roi_extractor.motion
    past = {}
    try:
        for motion in MOTIONS:
            extractor.motion = motion
            volumes, _ = extractor(boxes, batch_idx, fr["frustum"], batch, fr["depth_bins"], fr["stride"],
                                   gt_velocity=targets[:, 7:9])
            volumes = volumes[matched].mean(3)                                  # (M, T, C, Y, X)
            if volumes.shape[1] > 1:
                past[motion] = volumes[:, 1]
    finally:
        extractor.motion = own_motion
    dt = batch["time_offsets"].to(boxes)[batch_idx][matched]
    return dict(current=volumes[:, 0], past=past, dt=dt[:, 1] if dt.shape[1] > 1 else dt[:, 0],
                error=targets[matched, :2] - boxes[matched, :2],
                velocity_error=targets[matched, 7:9] - boxes[matched, 7:9], speed=targets[matched, 7:9].norm(dim=1))


def concat_sets(parts: list) -> dict:
    """One :func:`matched_volumes` dict (float32) from a list of them."""
    cat = lambda key: torch.cat([p[key] for p in parts]).float()  # noqa: E731
    return dict(current=cat("current"), dt=cat("dt"), error=cat("error"), speed=cat("speed"),
                velocity_error=cat("velocity_error"),
                past={m: torch.cat([p["past"][m] for p in parts]).float() for m in parts[0]["past"]})


def cost_of(current, past=None, dt=None):
    """Cost volumes (M, 2C + 1, 1, Y, X) of DORT's head: ``[V_0, V_t, Δt]``; the current frame's own
    ``[V_0, V_0, 0]`` without ``past``."""
    if past is None:
        past, dt = current, current.new_zeros(len(current))
    dt = dt[:, None, None, None].expand(-1, 1, *current.shape[2:])
    return torch.cat([current, past, dt.to(current)], 1)[:, :, None]


def ridge_readout(x_train, y_train, x_val, y_val, lam: float) -> dict:
    mu, sd = x_train.mean(0), x_train.std(0) + 1e-6
    a, b = (x_train - mu) / sd, (x_val - mu) / sd
    w = torch.linalg.solve(a.T @ a + lam * torch.eye(a.shape[1], dtype=a.dtype), a.T @ (y_train - y_train.mean(0)))
    pred = b @ w + y_train.mean(0)
    r2 = 1 - ((pred - y_val) ** 2).sum(0) / ((y_val - y_val.mean(0)) ** 2).sum(0)
    return dict(lam=lam, r2_x=float(r2[0]), r2_y=float(r2[1]),
                centre_error_before=float(y_val.norm(dim=1).mean()),
                centre_error_after=float((pred - y_val).norm(dim=1).mean()))


def fit_refine_net(net, train: tuple, y_train, val: tuple, y_val, loss: str, beta: float = 0.0,
                   steps: int = 200, batch_size: int = 128, lr: float = 1e-3, seed: int = 0,
                   outputs: slice = slice(0, 2)) -> dict:
    """Fits a copy of ``net`` (RefineNet) to the residuals (M, 2) from cost volumes :func:`cost_of`
    ``(*train)`` / ``(*val)``, built per batch, with its ``outputs`` (0:2 the BEV centre, 7:9 the
    velocity); ``loss`` is ``'l1'`` or ``'laplacian'`` (with ``beta``). Returns the val errors
    before and after (``centre_error_*``, whatever the target), and the per-proposal errors after
    (``errors``)."""
    from dort_plugin.models.losses import LaplacianLoss
    laplacian_loss = LaplacianLoss(beta=beta)

    def cost(parts, idx=None):
        return cost_of(*[None if t is None else (t if idx is None else t[idx]) for t in parts])

    torch.manual_seed(seed)
    net = copy.deepcopy(net).train()
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-2)
    for _ in range(steps):
        idx = torch.randint(len(y_train), (batch_size,))
        residuals, log_sigma = net(cost(train, idx))
        target = y_train[idx]
        if loss == "l1":
            value = (residuals[:, outputs] - target).abs().sum(1).mean()
        else:
            value = laplacian_loss(residuals[:, outputs], log_sigma[:, outputs], target)
        opt.zero_grad()
        value.backward()
        opt.step()
    net.eval()
    with torch.no_grad():
        errors = (y_val - net(cost(val))[0][:, outputs]).norm(dim=1)
    return dict(loss=loss, beta=beta, steps=steps, batch_size=batch_size,
                centre_error_before=float(y_val.norm(dim=1).mean()), centre_error_after=float(errors.mean()),
                errors=errors)


def finite_rows(data: dict, key: str) -> dict:
    """The proposals of a :func:`concat_sets` dict whose ``key`` target is finite."""
    keep = torch.isfinite(data[key]).all(1)
    out = {k: v[keep] for k, v in data.items() if k != "past"}
    return dict(out, past={m: v[keep] for m, v in data["past"].items()})


def temporal_signal(net, train: dict, val: dict, seeds, steps: int, batch_size: int = 128,
                    target: str = "error") -> dict:
    """Probes 4 and 5: the L1 fit from the current frame alone and from the past frame under each
    motion, per seed, to the ``target`` residual (``'error'``: the BEV centre, ``'velocity_error'``:
    the velocity, with the head's velocity outputs); val errors over all and over moving
    proposals, and paired differences."""
    from dort_plugin.analysis.statistics import mean_std, paired_difference

    train, val = finite_rows(train, target), finite_rows(val, target)
    if not len(train[target]) or not len(val[target]):
        return dict(target=target, skipped=f"no train or val proposal with a finite {target}")
    outputs = slice(7, 9) if target == "velocity_error" else slice(0, 2)

    inputs = {"current_only": lambda s: (s["current"], None, None)}
    inputs.update({m: (lambda s, m=m: (s["current"], s["past"][m], s["dt"])) for m in train["past"]})
    moving = val["speed"] > demo.MOVING_SPEED
    rows = {}
    for name, parts in inputs.items():
        runs = [fit_refine_net(net, parts(train), train[target], parts(val), val[target], "l1",
                               steps=steps, batch_size=batch_size, seed=seed, outputs=outputs) for seed in seeds]
        rows[name] = dict(all=[r["centre_error_after"] for r in runs],
                          moving=[float(r["errors"][moving].mean()) for r in runs])
    pairs = [("gt", "current_only"), ("pred", "current_only"), ("static", "current_only"), ("pred", "static"),
             ("gt", "pred")]
    diffs = [dict(a=a, b=b, subset=sub, **paired_difference(rows[a][sub], rows[b][sub]))
             for a, b in pairs if a in rows and b in rows for sub in ("all", "moving")]
    return dict(target=target, steps=steps, seeds=list(seeds), val_proposals=len(moving),
                val_moving=int(moving.sum()),
                before=dict(all=float(val[target].norm(dim=1).mean()),
                            moving=float(val[target][moving].norm(dim=1).mean())),
                rows={k: dict(v, all_mean=mean_std(v["all"]), moving_mean=mean_std(v["moving"]))
                      for k, v in rows.items()},
                differences=diffs)


# An untrained detector's proposals rarely lie within DORT's 2 m of a ground truth: the smoke modes
# match within 100 m so that every code path runs (their figures mean nothing anyway).
SMOKE_CFG_OPTIONS = {"model.assigner.max_distance": 100.0}


def untrained_checkpoint(cfg, path, seed: int = 0) -> Path:
    """Saves the freshly built (untrained, initialised from ``seed``) model of ``cfg`` as a checkpoint
    at ``path``: what the smoke modes measure in place of a trained one."""
    from dort_plugin.registry import MODELS

    torch.manual_seed(seed)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"state_dict": MODELS.build(cfg.model).state_dict()}, path)
    return path


def smoke_setup(tmp) -> tuple:
    """A generated 2-scene x 3-sample dataset in ``tmp`` and an untrained proposal detector:
    ``(root, detector config, detector checkpoint)``."""
    root = demo.ensure_dataset(Path(tmp) / "data", scenes=2, samples_per_scene=3)
    det_cfg = demo.detector_config(root, Path(tmp) / "detector", 1)
    return root, det_cfg, untrained_checkpoint(det_cfg, Path(tmp) / "detector" / "untrained.pth")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", help="a trained bevdepth_r18_2key_synthetic checkpoint")
    parser.add_argument("--root", default="data/synthetic")
    parser.add_argument("--train-batches", type=int, default=80)
    parser.add_argument("--val-batches", type=int, default=20)
    parser.add_argument("--work-dir", default="work_dirs/probe_frustum_signal")
    parser.add_argument("--temporal-steps", type=int, default=1000, help="fitting steps of probe 4")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="seeds of probe 4's fits")
    parser.add_argument("--depth-temperatures", type=float, nargs="*", default=[2.0, 3.0],
                        help="probe 1 also for the depth distribution tempered by these (depth_temperature)")
    parser.add_argument("--out", help="write the figures as JSON here")
    parser.add_argument("--smoke", action="store_true",
                        help="an untrained detector on a tiny generated dataset, to check that it runs")
    args = parser.parse_args()
    if not args.smoke and not args.checkpoint:
        parser.error("--checkpoint is required (or --smoke)")
    with tempfile.TemporaryDirectory() as tmp:
        fit_options, cfg_options = {}, {}
        if args.smoke:
            root, _, args.checkpoint = smoke_setup(tmp)
            args.root, args.work_dir = str(root), str(Path(tmp) / "probe")
            args.train_batches, args.val_batches, args.temporal_steps, args.seeds = 2, 1, 2, [0, 1]
            fit_options, cfg_options = dict(steps=2, batch_size=8), SMOKE_CFG_OPTIONS
        probe(args, fit_options, cfg_options)


def probe(args, fit_options: dict, cfg_options: dict) -> None:
    """The three probes of the module docstring for ``args.checkpoint``; prints them (and writes
    ``args.out``). ``fit_options`` override :func:`fit_refine_net`'s schedule, ``cfg_options`` the
    DORT config."""
    root = demo.ensure_dataset(args.root)
    # The schedule is irrelevant here (nothing is trained); the configs only need a valid one.
    det_cfg = demo.detector_config(root, args.work_dir, 1)
    cfg = demo.dort_config(det_cfg, args.checkpoint, "pred", args.work_dir, 1)
    cfg.merge_from_dict({"model.cache_detector_outputs": False, "model.cache_dir": None, **cfg_options})
    for t in cfg.train_dataloader.dataset.pipeline:  # the detector runs here: it needs the images that
        if t["type"] == "LoadMultiViewImages":       # DORT's config drops once its cache is complete
            t["with_images"] = True
    runner = Runner(cfg, work_dir=cfg.work_dir, progress=False)
    model = runner.model.eval()

    depth_rows, sets = [], {}
    with torch.no_grad():
        for split, limit in (("train", args.train_batches), ("val", args.val_batches)):
            parts = []
            for batch in batches(runner, cfg, split, limit):
                feats = model.extract_feat(batch)
                if split == "val":
                    depth_rows += depth_at_objects(model, batch, feats, args.depth_temperatures)
                parts.append(matched_volumes(model, batch, feats))
            if not parts:
                raise SystemExit(f"probe_frustum_signal: the {split} split of {root} gave no batch")
            sets[split] = concat_sets(parts)

    depth, readout, fits, temporal, velocity = None, [], [], None, None
    if depth_rows:
        err = torch.tensor(depth_rows)
        depth = dict(boxes=len(err), mode_error_median=float(err[:, 0].abs().median()),
                     expected_error_median=float(err[:, 1].abs().median()),
                     share_mode_within_1p5m=float((err[:, 0].abs() < 1.5).double().mean()),
                     peak_probability_median=float(err[:, 2].median()),
                     spread_median=float(err[:, 3].median()),
                     error_over_spread_median=depth_calibration(err[:, 1], err[:, 3])["error_over_spread_median"],
                     tempered={str(t): depth_calibration(err[:, 4 + 2 * i], err[:, 5 + 2 * i])
                               for i, t in enumerate(args.depth_temperatures)})
        print(f"depth at {depth['boxes']} val objects: median |error| {depth['mode_error_median']:.2f} m (most "
              f"likely bin), {depth['expected_error_median']:.2f} m (expected depth); "
              f"{100 * depth['share_mode_within_1p5m']:.0f}% within 1.5 m; median peak probability "
              f"{depth['peak_probability_median']:.2f}; median spread {depth['spread_median']:.2f} m, "
              f"|error| / spread {depth['error_over_spread_median']:.2f}")
        for t, c in depth["tempered"].items():
            print(f"  tempered, depth_temperature={t}: median |error| {c['expected_error_median']:.2f} m (expected "
                  f"depth), spread {c['spread_median']:.2f} m, |error| / spread {c['error_over_spread_median']:.2f}")
    else:
        print("depth at val objects: skipped, no val ground-truth centre lies in a camera within the frustum's "
              "depth range")
    counts = {k: len(v["error"]) for k, v in sets.items()}
    if min(counts.values()) == 0:
        print(f"ridge read-out and RefineNet fits: skipped, {counts['train']} train / {counts['val']} val "
              f"proposals matched a ground truth (within {model.assigner.max_distance} m, same class); "
              "is the detector trained?")
    else:
        train, val = sets["train"], sets["val"]
        readout = [ridge_readout(train["current"].flatten(1).double(), train["error"].double(),
                                 val["current"].flatten(1).double(), val["error"].double(), lam)
                   for lam in (10.0, 100.0, 1000.0)]
        fits = [fit_refine_net(model.refine_head.net, (train["current"], None, None), train["error"],
                               (val["current"], None, None), val["error"], loss, beta, **fit_options)
                for loss, beta in (("l1", 0.0), ("laplacian", 0.0), ("laplacian", 1.0))]
        for r in fits:
            r.pop("errors")
        print(f"ridge read-out of the BEV centre error ({counts['train']} train / {counts['val']} val "
              f"matched proposals, {train['current'][0].numel()} features):")
        for r in readout:
            print(f"  lambda {r['lam']:>6.0f}: val R^2 x {r['r2_x']:+.3f} y {r['r2_y']:+.3f}; centre error "
                  f"{r['centre_error_before']:.3f} -> {r['centre_error_after']:.3f} m")
        print(f"RefineNet fitted alone to the same proposals ({fits[0]['steps']} steps of "
              f"{fits[0]['batch_size']}):")
        for r in fits:
            name = "L1" if r["loss"] == "l1" else f"Laplacian beta={r['beta']:g}"
            print(f"  {name:<20} val centre error {r['centre_error_before']:.3f} -> {r['centre_error_after']:.3f} m")
        if train["past"]:
            temporal, velocity = (temporal_signal(model.refine_head.net, train, val, args.seeds,
                                                  args.temporal_steps, fit_options.get("batch_size", 128), target)
                                  for target in ("error", "velocity_error"))
            print_temporal(temporal)
            print_temporal(velocity)
        else:
            print("temporal signal: skipped, the config has one frame")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(checkpoint=args.checkpoint, depth=depth, readout=readout, refine_net_fits=fits,
                           temporal_signal=temporal, velocity_signal=velocity), f, indent=2)


def print_temporal(t: dict) -> None:
    what, unit = ("velocity", "m/s") if t["target"] == "velocity_error" else ("temporal", "m")
    if "skipped" in t:
        print(f"{what} signal: skipped, {t['skipped']}")
        return
    print(f"{what} signal: RefineNet fitted alone (L1, {t['steps']} steps, seeds {t['seeds']}) from the "
          f"current frame or the past frame warped by each motion; val {t['target']} ({unit}), "
          f"{t['val_proposals']} proposals ({t['val_moving']} moving), before "
          f"{t['before']['all']:.3f} / {t['before']['moving']:.3f}:")
    for name, r in t["rows"].items():
        a, m = r["all_mean"], r["moving_mean"]
        print(f"  {name:<13} all {a['mean']:.3f} ± {a['std']:.3f}   moving {m['mean']:.3f} ± {m['std']:.3f}")
    for d in t["differences"]:
        print(f"  {d['a']} - {d['b']} ({d['subset']}): {d['mean']:+.4f} ± {d['se']:.4f} (paired over seeds)")


if __name__ == "__main__":
    main()
