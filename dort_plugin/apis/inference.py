"""Evaluating a checkpoint: the config's test loop, optionally with tracking, and its metrics."""
from __future__ import annotations

from dort_plugin.engine.runner import Runner
from dort_plugin.evaluation.submission import predictions_to_submission, write_submission
from dort_plugin.tracking.hook import TrackerHook


def evaluate_checkpoint(cfg, checkpoint, out=None, track=False, track_out=None, device=None,
                        progress=True, seed=None) -> dict:
    """Runs the test loop of ``cfg`` with ``checkpoint``.

    Args:
        cfg: the config (its ``test_dataloader``, ``test_evaluator``, ``tracker``, ``work_dir``).
        checkpoint: the weights (loaded strictly).
        out: write the detection submission JSON here, optional.
        track: track the detections (``TrackerHook``) and evaluate tracking too.
        track_out: write the tracking submission JSON here (with ``track``), optional.
        device, progress, seed: as :class:`~dort_plugin.engine.runner.Runner` takes them.

    Returns:
        ``metrics`` (flat scalars), ``summaries`` (devkit-schema dicts), ``predictions`` (with
        ``track_ids`` when tracking) and ``infos`` of the evaluated samples.
    """
    runner = Runner(cfg, work_dir=cfg.work_dir, seed=seed, device=device, progress=progress)
    runner.load_weights(checkpoint, strict=True)
    if track:
        runner.register_hook(TrackerHook(tracker=cfg.get("tracker"), out_file=track_out))
    evaluator_cfg = dict(cfg.get("test_evaluator") or dict(type="NuScenesMetric"))
    evaluator_cfg["tracking"] = bool(track)
    metrics = runner.test(cfg["test_dataloader"], evaluator_cfg)
    if out:
        write_submission(out, predictions_to_submission(runner.last_results, runner.last_dataset.infos))
    return dict(metrics=metrics, summaries=runner.last_evaluator.summaries,
                predictions=runner.last_results, infos=runner.last_dataset.infos)
