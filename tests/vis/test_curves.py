"""Training curves: the log reader (appended runs, resume), the smoothing, the plot and ``dort plot-log``."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from dort_plugin.cli import main
from dort_plugin.vis.curves import PANEL_SIZE, draw_curves, run_names, smooth
from dort_plugin.vis.plot_axes import PALETTE, PlotFrame
from dort_plugin.vis.train_log import default_keys, read_train_log


def write_log(path, records):
    path.mkdir(parents=True, exist_ok=True)
    (path / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    return path


def train(it, loss, **extra):
    return {"event": "train", "epoch": 1, "iter": it, "lr": 1e-3, "loss": loss, **extra}


def test_reader_keeps_the_last_run_and_truncates_at_a_resume(tmp_path):
    run = write_log(tmp_path / "a", [train(10, 5.0), train(20, 4.0),                    # a first run ...
                                     train(10, 3.0, loss_depth=1.0), train(20, 2.5, loss_depth=0.9),
                                     train(30, 2.0, loss_depth=0.8),                      # ... then a new one
                                     {"event": "resume", "iter": 20},                     # resumed from iter 20
                                     train(30, 1.9, loss_depth=0.7), {"event": "stopped", "iter": 30}])
    curves = read_train_log(run)
    assert curves["loss"] == ([10, 20, 30], [3.0, 2.5, 1.9])
    assert curves["loss_depth"] == ([10, 20, 30], [1.0, 0.9, 0.7])
    assert "epoch" not in curves and "event" not in curves
    assert default_keys([curves, {"loss_bbox": ([1], [1.0])}]) == ["loss", "loss_bbox", "loss_depth"]


def test_reader_names_the_bad_line(tmp_path):
    (tmp_path / "log.jsonl").write_text(json.dumps(train(10, 1.0)) + "\n{oops\n")
    with pytest.raises(ValueError, match=r"log.jsonl:2: not a JSON record"):
        read_train_log(tmp_path)
    with pytest.raises(FileNotFoundError, match="no training log"):
        read_train_log(tmp_path / "missing")


def test_smooth_is_the_debiased_ema():
    np.testing.assert_allclose(smooth([1.0, 3.0], 0.5), [1.0, (0.25 + 1.5) / 0.75])
    np.testing.assert_allclose(smooth([2.0, 7.0, 1.0], 0.0), [2.0, 7.0, 1.0])
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        smooth([1.0], 1.0)


def test_plot_frame_maps_data_to_pixels():
    frame = PlotFrame(np.zeros((300, 400, 3), np.uint8), (100, 50, 300, 250), (0, 10), (0, 1))
    np.testing.assert_array_equal(frame.to_px(5.0, 0.5), [200, 150])
    np.testing.assert_array_equal(frame.to_px([0.0, 10.0], [0.0, 1.0]), [[100, 250], [300, 50]])


def test_curves_overlay_runs_in_their_colours():
    runs = {"a": {"loss": ([10, 20, 30], [3.0, 2.0, 1.0])}, "b": {"loss": ([10, 20], [2.5, 2.5])},
            "c": {}}
    img = draw_curves(runs, ["loss"], weight=0.0)
    assert img.shape[1] == PANEL_SIZE[0] and img.shape[0] > PANEL_SIZE[1]
    panel = img[-PANEL_SIZE[1]:]
    for k in (0, 1):
        assert (np.abs(panel.astype(int) - PALETTE[k]).sum(-1) < 30).sum() > 50, k
    # Run b is constant at 2.5: its pixels form one horizontal row.
    rows = np.flatnonzero((np.abs(panel.astype(int) - PALETTE[1]).sum(-1) < 30).any(axis=1))
    assert rows.max() - rows.min() <= 3


def test_run_names_differ():
    assert run_names(["w/x/dort_pred", "w/y/dort_pred", "w/z"]) == ["x/dort_pred", "y/dort_pred", "w/z"]


def test_plot_log_command(tmp_path, capsys):
    a = write_log(tmp_path / "static", [train(i, 3.0 / i, loss_refine=2.0 / i) for i in range(10, 60, 10)])
    b = write_log(tmp_path / "pred", [train(i, 2.0 / i, loss_refine=1.0 / i) for i in range(10, 60, 10)])
    out = tmp_path / "curves.png"
    assert main(["plot-log", str(a), str(b / "log.jsonl"), "--out", str(out)]) == 0
    assert "loss, loss_refine of 2 run(s)" in capsys.readouterr().out
    img = cv2.imread(str(out))
    assert img.shape[0] > 2 * PANEL_SIZE[1]                        # legend + one panel per key
    assert main(["plot-log", str(a), "--keys", "lr", "--out", str(out)]) == 0
    with pytest.raises(SystemExit, match=r"loss_depth logged by none of .*\(logged: .*loss_refine"):
        main(["plot-log", str(a), "--keys", "loss_depth", "--out", str(out)])
    with pytest.raises(SystemExit, match="1 labels for 2 work dirs"):
        main(["plot-log", str(a), str(b), "--labels", "x", "--out", str(out)])
    with pytest.raises(SystemExit, match="no training log"):
        main(["plot-log", str(tmp_path / "nope"), "--out", str(out)])
