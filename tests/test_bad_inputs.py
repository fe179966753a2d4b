"""Bad input across the ``dort`` CLI: each case exits non-zero with one named error, no traceback.

Every case corrupts one thing in a copy of the tiny synthetic dataset (or a result file, a config,
a checkpoint) and asserts the exit code, that no traceback is printed, and that the message names
the file, key or sample (and the field) that is wrong.
"""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dort_plugin.cli import main
from dort_plugin.datasets.nuscenes_dataset import NuScenesDataset
from dort_plugin.evaluation.submission import predictions_to_submission, write_submission

ROOT = Path(__file__).resolve().parents[1]
VERSION = "v1.0-trainval"
CONFIG = ROOT / "configs/bevdepth/bevdepth_r18_synthetic.py"


def dataset_copy(synthetic_root, dst):
    """A copy of the tables (the image and lidar folders linked, not copied)."""
    dst.mkdir()
    shutil.copytree(synthetic_root / VERSION, dst / VERSION)
    for name in ("samples", "maps"):
        (dst / name).symlink_to(synthetic_root / name)
    return dst


def edit_table(root, table, edit):
    """Apply ``edit(records)`` to a table; returns (path, the token of the first edited record)."""
    path = root / VERSION / f"{table}.json"
    records = json.loads(path.read_text())
    token = edit(records)
    path.write_text(json.dumps(records))  # json writes NaN as the literal NaN, which it reads back
    return path, token


def first_camera_calibration(records):
    return next(r for r in records if r.get("camera_intrinsic"))


def set_field(pick, key, value):
    def edit(records):
        record = pick(records)
        record[key] = value
        return record["token"]
    return edit


TABLE_CASES = {
    "zero calibration quaternion": ("calibrated_sensor", set_field(lambda r: r[0], "rotation", [0, 0, 0, 0]),
                                    "field 'rotation' is a zero quaternion"),
    "NaN calibration quaternion": ("calibrated_sensor", set_field(lambda r: r[0], "rotation", [float("nan"), 0, 0, 1]),
                                   "field 'rotation' is not finite"),
    "singular intrinsic": ("calibrated_sensor", set_field(first_camera_calibration, "camera_intrinsic",
                                                          [[0, 0, 0], [0, 0, 0], [0, 0, 1]]),
                           "field 'camera_intrinsic' is not a camera matrix"),
    "NaN ego pose": ("ego_pose", set_field(lambda r: r[0], "translation", [float("nan"), 0, 0]),
                     "field 'translation' is not finite"),
    "singular ego pose": ("ego_pose", set_field(lambda r: r[0], "rotation", [0, 0, 0, 0]),
                          "field 'rotation' is a zero quaternion"),
    "zero-size annotation": ("sample_annotation", set_field(lambda r: r[0], "size", [1.8, 0.0, 1.5]),
                             "field 'size' must be positive"),
    "string in a number field": ("sample_annotation", set_field(lambda r: r[0], "translation", ["1", 2, 3]),
                                 "field 'translation' is ['1', 2, 3], expected numbers"),
}


@pytest.mark.parametrize("case", sorted(TABLE_CASES))
def test_create_infos_names_the_table_record_field_and_sample(synthetic_root, tmp_path, capsys, case):
    table, edit, problem = TABLE_CASES[case]
    root = dataset_copy(synthetic_root, tmp_path / "data")
    path, token = edit_table(root, table, edit)
    assert main(["create-infos", "--root", str(root), "--version", VERSION]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert f"dort create-infos: error: {path}: {table} record {token} {problem}" in err
    assert "(sample " in err
    assert not (root / f"dort_infos_{VERSION}.json").exists()


@pytest.mark.parametrize("content, problem", [
    (b"\x89\xff\xfe binary \x00\x01", "is not valid JSON"),
    (b"[" * 100_000 + b"]" * 100_000, "is nested too deeply to be a table"),
], ids=["binary", "deep"])
def test_unreadable_tables_name_the_file(synthetic_root, tmp_path, capsys, content, problem):
    root = dataset_copy(synthetic_root, tmp_path / "data")
    path = root / VERSION / "ego_pose.json"
    path.write_bytes(content)
    assert main(["create-infos", "--root", str(root), "--version", VERSION]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and f"table 'ego_pose': {path} {problem}" in err


def test_a_truncated_jpeg_names_the_image_file(synthetic_root, tmp_path, capsys):
    root = dataset_copy(synthetic_root, tmp_path / "data")
    info = NuScenesDataset(root, VERSION, "val").infos[0]
    rel = info["cams"]["CAM_FRONT"]["path"]
    (root / "samples").unlink()
    shutil.copytree(synthetic_root / "samples", root / "samples")
    image = root / rel
    image.write_bytes(image.read_bytes()[: image.stat().st_size // 2])
    assert main(["vis", "--root", str(root), "--split", "val", "--sample", info["token"],
                 "--out", str(tmp_path / "vis.png")]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert (f"{image}: image of CAM_FRONT for sample {info['token']!r} is truncated "
            "(no end-of-image marker") in err
    assert not (tmp_path / "vis.png").exists()


@pytest.fixture(scope="module")
def good_results(synthetic_root, tmp_path_factory):
    """A valid detection result file of the val split (the ground truth, scored 0.5)."""
    infos = NuScenesDataset(synthetic_root, VERSION, "val").infos
    preds = [{"sample_token": i["token"], "boxes": i["ann"]["boxes"], "scores": np.full(len(i["ann"]["boxes"]), 0.5),
              "labels": i["ann"]["labels"]} for i in infos]
    for p in preds:
        p["boxes"] = np.nan_to_num(np.asarray(p["boxes"]))
    path = tmp_path_factory.mktemp("results") / "good.json"
    write_submission(path, predictions_to_submission(preds, infos))
    return path


def corrupt_first_record(field, value):
    def edit(data):
        token = next(t for t, recs in data["results"].items() if recs)
        data["results"][token][0][field] = value
        return f"sample {token} box 0: field '{field}'"
    return edit


RESULT_CASES = {
    "string translation": (corrupt_first_record("translation", ["1.0", 2.0, 3.0]), "must hold numbers"),
    "boolean size": (corrupt_first_record("size", [True, 1.0, 1.0]), "must hold numbers"),
    "string score": (corrupt_first_record("detection_score", "0.9"), "must be a finite number"),
    "boolean score": (corrupt_first_record("detection_score", True), "must be a finite number"),
    "huge translation": (corrupt_first_record("translation", [1e308, 0.0, 0.0]), "is out of range"),
}


@pytest.mark.parametrize("command", ["eval", "track", "vis"])
@pytest.mark.parametrize("case", sorted(RESULT_CASES))
def test_bad_result_files_name_the_sample_box_and_field(synthetic_root, good_results, tmp_path, capsys,
                                                        case, command):
    edit, problem = RESULT_CASES[case]
    data = json.loads(good_results.read_text())
    where = edit(data)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    token = where.split()[1]
    argv = {"eval": ["eval", "--root", str(synthetic_root), "--split", "val", "--results", str(bad)],
            "track": ["track", "--root", str(synthetic_root), "--split", "val", "--results", str(bad),
                      "--out", str(tmp_path / "trk.json")],
            "vis": ["vis", "--root", str(synthetic_root), "--split", "val", "--sample", token,
                    "--results", str(bad), "--out", str(tmp_path / "vis.png")]}[command]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert f"{bad}: {where} {problem}" in err


@pytest.mark.parametrize("content, problem", [
    (b"\xff\xd8\xff\xe0 a JPEG, not JSON", "not a JSON text file (byte 0 is not UTF-8)"),
    (b"[" * 100_000 + b"]" * 100_000, "the JSON is nested too deeply to be a result file"),
], ids=["binary", "deep"])
@pytest.mark.parametrize("command", ["eval", "vis"])
def test_unreadable_result_files_name_the_file(synthetic_root, tmp_path, capsys, content, problem, command):
    bad = tmp_path / "bad.json"
    bad.write_bytes(content)
    argv = (["eval", "--root", str(synthetic_root), "--split", "val", "--results", str(bad)] if command == "eval"
            else ["vis", "--root", str(synthetic_root), "--results", str(bad), "--out", str(tmp_path / "v.png")])
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and f"{bad}: {problem}" in err


def test_project_errors_of_train_test_track_and_analyze_are_one_line(synthetic_root, tmp_path, capsys):
    cases = [
        (["train", str(CONFIG), "--cfg-options", "train_cfg.max_epochs=abc", "--work-dir", str(tmp_path / "w"),
          "--device", "cpu"], "config key train_cfg.max_epochs must be an integer, got 'abc'"),
        (["train", str(tmp_path / "missing.py")], f"config file not found: {tmp_path / 'missing.py'}"),
        (["test", str(CONFIG), str(tmp_path / "none.pth"), "--work-dir", str(tmp_path / "w"), "--device", "cpu"],
         f"checkpoint not found: {tmp_path / 'none.pth'}"),
        (["track", "--root", str(synthetic_root), "--results", str(tmp_path / "r.json"), "--out",
          str(tmp_path / "o.json"), "--config", str(tmp_path / "tracker.py")],
         f"config file not found: {tmp_path / 'tracker.py'}"),
        (["analyze", "depth-bias", "--root", str(tmp_path / "nowhere")],
         f"nuScenes tables not found: {tmp_path / 'nowhere' / 'v1.0-trainval'} is not a directory"),
    ]
    for argv, message in cases:
        assert main(argv) == 1, argv
        err = capsys.readouterr().err
        assert "Traceback" not in err, argv
        assert f"dort {argv[0]}: error: {message}" in err, (argv, err)


def test_the_real_cli_prints_one_line(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("DORT_DEBUG", None)
    argv = [sys.executable, "-m", "dort_plugin.cli", "train", str(tmp_path / "missing.py")]
    plain = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=120)
    assert plain.returncode == 1
    assert plain.stderr.strip() == f"dort train: error: config file not found: {tmp_path / 'missing.py'}"


@pytest.mark.parametrize("argv, env", [
    (["train", "MISSING", "--debug"], {}),
    (["--debug", "train", "MISSING"], {}),
    (["train", "MISSING"], {"DORT_DEBUG": "1"}),
], ids=["flag-after", "flag-before", "env"])
def test_debug_lets_the_error_through_for_its_traceback(tmp_path, monkeypatch, argv, env):
    from registry import ConfigError
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    with pytest.raises(ConfigError, match="config file not found"):
        main([str(tmp_path / "missing.py") if a == "MISSING" else a for a in argv])
