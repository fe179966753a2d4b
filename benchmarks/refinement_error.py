"""How far a trained DORT moves its matched proposals towards the ground truth, per iteration.

For every proposal of the frozen detector matched to a ground truth (``DORT.assign_targets``: same class,
BEV distance under the assigner's ``max_distance``) on the val split, the BEV centre error and the velocity
error before refinement and after each of the k iterations, and, by the proposal's own centre
error (0-0.5, 0.5-1, 1-1.5, 1.5-2 m), the mean error after refinement and the shares within the
0.5 m and 1 m matching thresholds of the nuScenes mAP; ``--min-speed 0.5`` counts moving objects
only. By the ground truth's speed (0-0.2, 0.2-3, 3-7, 7+ m/s) it gives the velocity error of the
proposals and of the refined boxes, the proposals' mean speed against the true one, the share
of proposals whose velocity points more than 90 degrees away from the true one (a warp by such a
velocity moves the past volume the wrong way), and their BEV centre error before and after
refinement (a motion warp should place the fast objects better than a static one). This isolates
the refinement from the ranking that mAP adds on top (docs/results.md, "One trunk per attribute group").

    python benchmarks/refinement_error.py --config work_dirs/demo/dort_pred/config.py \\
        --checkpoint work_dirs/demo/dort_pred/latest.pth

With no matched proposal (an untrained detector, or no ground truth faster than ``--min-speed``) it
says so and measures nothing. ``--smoke`` measures an untrained DORT around an untrained detector on
a generated 2-scene dataset in a temporary directory (2 batches, proposals matched within 100 m), so
the test suite keeps the script running; its figures mean nothing.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import torch

# The val batches with annotations, as the probes read them; the smoke mode's untrained models.
from probe_frustum_signal import SMOKE_CFG_OPTIONS, batches, smoke_setup, untrained_checkpoint

from dort_plugin import demo
from dort_plugin.engine.checkpoint import load_checkpoint
from dort_plugin.engine.runner import Runner
from registry import CfgOptionsAction, Config

BINS = ((0.0, 0.5), (0.5, 1.0), (1.0, 1.5), (1.5, 2.0))
SPEED_BINS = ((0.0, 0.2), (0.2, 3.0), (3.0, 7.0), (7.0, float("inf")))


def refinement_errors(model, batch, min_speed: float = 0.0) -> tuple:
    """Centre errors (M, k + 1) and velocity errors (M', k + 1) of the matched proposals: before
    refinement, then after each iteration (M' of them have a ground-truth velocity), the
    velocities (M', 2, 2): the proposal's and the ground truth's, and the centre errors (M', k + 1)
    of those M'. With ``min_speed`` > 0 only proposals matched to ground truth faster than that
    (m/s) count."""
    feats = model.compute_feat(batch)
    props = model.get_proposals(batch, feats, training=False)
    boxes, labels, batch_idx, _ = model.select_proposals(props)
    targets, matched = model.assign_targets(boxes, labels, batch_idx, batch)
    if min_speed > 0:
        matched = matched & (torch.nan_to_num(targets[:, 7:9].norm(dim=1), nan=0.0) > min_speed)
    final, iterations = model.refine(boxes, batch_idx, feats, batch)
    steps = [it["boxes"] for it in iterations] + [final]
    has_vel = matched & torch.isfinite(targets[:, 7:9]).all(1)
    centre = torch.stack([(s[matched, :2] - targets[matched, :2]).norm(dim=1) for s in steps], 1)
    velocity = torch.stack([(s[has_vel, 7:9] - targets[has_vel, 7:9]).norm(dim=1) for s in steps], 1)
    return centre, velocity, torch.stack([boxes[has_vel, 7:9], targets[has_vel, 7:9]], 1), centre[has_vel[matched]]


def by_speed(velocity: torch.Tensor, pairs: torch.Tensor, centre: torch.Tensor | None = None) -> list:
    """Rows of :data:`SPEED_BINS`: velocity errors (M', k + 1) and (proposal, truth) velocities
    (M', 2, 2) of the proposals whose ground truth moves that fast, and with ``centre`` (M', k + 1)
    their BEV centre errors before and after refinement (where a motion warp should pay most)."""
    speed = pairs[:, 1].norm(dim=1)
    rows = []
    for lo, hi in SPEED_BINS:
        sel = (speed >= lo) & (speed < hi)
        if not bool(sel.any()):
            continue
        proposal, truth = pairs[sel, 0], pairs[sel, 1]
        backwards = (proposal * truth).sum(1) < 0
        rows.append(dict(bin=[lo, hi], proposals=int(sel.sum()), speed=float(speed[sel].mean()),
                         proposal_speed=float(proposal.norm(dim=1).mean()),
                         error_before=float(velocity[sel, 0].mean()), error_after=float(velocity[sel, -1].mean()),
                         backwards=float(backwards.float().mean()) if lo > 0 else float("nan"),
                         **({} if centre is None else dict(centre_before=float(centre[sel, 0].mean()),
                                                           centre_after=float(centre[sel, -1].mean())))))
    return rows


def summarise(centre: torch.Tensor, velocity: torch.Tensor, pairs: torch.Tensor | None = None,
              centre_moving: torch.Tensor | None = None) -> dict:
    rows = []
    for lo, hi in BINS:
        sel = (centre[:, 0] >= lo) & (centre[:, 0] < hi)
        after = centre[sel, -1]
        rows.append(dict(bin=[lo, hi], proposals=int(sel.sum()), error_before=float(centre[sel, 0].mean()),
                         error_after=float(after.mean()), within_0p5_after=float((after < 0.5).float().mean()),
                         within_1_after=float((after < 1.0).float().mean())))
    return dict(proposals=len(centre), centre_error=[float(x) for x in centre.mean(0)],
                velocity_error=[float(x) for x in velocity.mean(0)],
                within_0p5=[float((centre[:, 0] < 0.5).float().mean()), float((centre[:, -1] < 0.5).float().mean())],
                within_1=[float((centre[:, 0] < 1.0).float().mean()), float((centre[:, -1] < 1.0).float().mean())],
                by_proposal_error=rows, by_speed=[] if pairs is None else by_speed(velocity, pairs, centre_moving))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", help="the DORT config (e.g. the work dir's config.py)")
    parser.add_argument("--checkpoint")
    parser.add_argument("--split", default="val")
    parser.add_argument("--root", help="read --split from the dataset at this root (default: the detector's own), "
                        "e.g. an extra set that neither the detector nor DORT trained on")
    parser.add_argument("--batches", type=int, default=100,
                        help="at most this many batches of the training loader's size")
    parser.add_argument("--min-speed", type=float, default=0.0,
                        help="count only proposals matched to ground truth faster than this (m/s)")
    parser.add_argument("--cfg-options", nargs="+", action=CfgOptionsAction, default={}, metavar="KEY=VALUE",
                        help="override entries of the DORT config (e.g. model.assigner.max_distance=1.0)")
    parser.add_argument("--work-dir", default="work_dirs/refinement_error")
    parser.add_argument("--out", help="write the figures as JSON here")
    parser.add_argument("--smoke", action="store_true",
                        help="an untrained DORT on a tiny generated dataset, to check that it runs")
    args = parser.parse_args()
    if not args.smoke and not (args.config and args.checkpoint):
        parser.error("--config and --checkpoint are required (or --smoke)")
    with tempfile.TemporaryDirectory() as tmp:
        if args.smoke:
            _, det_cfg, det_ckpt = smoke_setup(tmp)
            cfg = demo.dort_config(det_cfg, det_ckpt, "pred", Path(tmp) / "dort", 1)
            cfg.merge_from_dict(SMOKE_CFG_OPTIONS)
            args.checkpoint = untrained_checkpoint(cfg, Path(tmp) / "dort" / "untrained.pth")
            args.work_dir, args.batches = str(Path(tmp) / "refinement_error"), 2
        else:
            cfg = Config.fromfile(args.config)
        cfg.merge_from_dict(args.cfg_options)
        measure(cfg, args)


def measure(cfg: Config, args) -> None:
    """Prints (and writes to ``args.out``) the refinement errors of DORT ``cfg`` with the weights of
    ``args.checkpoint`` on ``args.split``."""
    cfg.merge_from_dict({"model.cache_detector_outputs": False, "model.cache_dir": None})
    runner = Runner(cfg, work_dir=args.work_dir, progress=False)
    model = runner.model
    if not args.smoke:  # the smoke run's DORT stays untrained
        state = load_checkpoint(args.checkpoint)
        model.load_state_dict(state.get("state_dict", state))
    model.eval()
    centres, velocities, pairs, centres_v = [], [], [], []
    with torch.no_grad():
        for batch in batches(runner, cfg, args.split, args.batches, args.root):
            c, v, p, cv = refinement_errors(model, batch, args.min_speed)
            centres.append(c)
            velocities.append(v)
            pairs.append(p)
            centres_v.append(cv)
    if not sum(len(c) for c in centres):
        print(f"0 matched proposals on {args.split} ({len(centres)} batches): no proposal lies within "
              f"{model.assigner.max_distance} m of a same-class ground truth"
              + (f" faster than {args.min_speed} m/s" if args.min_speed > 0 else "")
              + "; nothing to measure (is the detector trained?)")
        return
    out = summarise(torch.cat(centres), torch.cat(velocities), torch.cat(pairs), torch.cat(centres_v))
    print(f"{out['proposals']} matched proposals on {args.split}")
    print("centre error (m), proposal then each iteration:", " ".join(f"{x:.3f}" for x in out["centre_error"]))
    print("velocity error (m/s):                           ", " ".join(f"{x:.3f}" for x in out["velocity_error"]))
    print(f"within 0.5 m: {out['within_0p5'][0]:.3f} -> {out['within_0p5'][1]:.3f}; "
          f"within 1 m: {out['within_1'][0]:.3f} -> {out['within_1'][1]:.3f}")
    print("proposal error bin   n   before  after  <0.5m  <1m")
    for r in out["by_proposal_error"]:
        print(f"  [{r['bin'][0]:.1f}, {r['bin'][1]:.1f}) m  {r['proposals']:4d}  {r['error_before']:.3f}  "
              f"{r['error_after']:.3f}  {r['within_0p5_after']:.3f}  {r['within_1_after']:.3f}")
    print("true speed bin (m/s)   n   speed  proposal speed  velocity error before  after  backwards  "
          "centre error before  after")
    for r in out["by_speed"]:
        print(f"  [{r['bin'][0]:.1f}, {r['bin'][1]:.1f})  {r['proposals']:5d}  {r['speed']:5.2f}  "
              f"{r['proposal_speed']:14.2f}  {r['error_before']:21.2f}  {r['error_after']:5.2f}  "
              f"{r['backwards']:9.2f}  {r['centre_before']:19.3f}  {r['centre_after']:5.3f}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
