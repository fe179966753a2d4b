"""Every writer of the project under a file size limit (a full disk): the write fails with an
error and the previous file stays intact, with no temporary left beside it.

The limit is ``RLIMIT_FSIZE`` in a child process, with ``SIGXFSZ`` ignored so that the write
raises ``OSError`` (EFBIG) instead of killing the child.
"""
import json
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VERSION = "v1.0-trainval"
LIMIT = 2048  # bytes: above each "previous" file below, below each new one


def limited():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT, LIMIT))


def run_limited(argv):
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    env.pop("DORT_DEBUG", None)
    return subprocess.run(argv, env=env, capture_output=True, text=True, timeout=240, preexec_fn=limited)


def assert_kept(path, previous: bytes):
    assert path.read_bytes() == previous
    assert not list(path.parent.glob(f".{path.name}.*.tmp"))


@pytest.fixture
def previous_file(tmp_path):
    def make(name):
        path = tmp_path / name
        path.write_text(json.dumps({"previous": "content"}))
        return path, path.read_bytes()
    return make


def test_create_infos_keeps_the_previous_cache(synthetic_root, previous_file, tmp_path):
    out, before = previous_file("infos.json")
    proc = run_limited([sys.executable, "-m", "dort_plugin.cli", "create-infos", "--root", str(synthetic_root),
                        "--version", VERSION, "--out", str(out)])
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert "dort create-infos: error: [Errno 27] File too large" in proc.stderr
    assert_kept(out, before)


@pytest.fixture(scope="module")
def results_file(synthetic_root, tmp_path_factory):
    """A detection result file of the val split (unrestricted)."""
    import numpy as np

    from dort_plugin.datasets.nuscenes_dataset import NuScenesDataset
    from dort_plugin.evaluation.submission import predictions_to_submission, write_submission
    infos = NuScenesDataset(synthetic_root, VERSION, "val").infos
    preds = [{"sample_token": i["token"], "boxes": np.nan_to_num(i["ann"]["boxes"]),
              "scores": np.full(len(i["ann"]["boxes"]), 0.9), "labels": i["ann"]["labels"]} for i in infos]
    return write_submission(tmp_path_factory.mktemp("res") / "det.json", predictions_to_submission(preds, infos))


@pytest.mark.parametrize("command", ["eval", "track"])
def test_eval_and_track_outputs_keep_the_previous_file(synthetic_root, results_file, previous_file, command):
    out, before = previous_file(f"{command}.json")
    argv = [sys.executable, "-m", "dort_plugin.cli", command, "--root", str(synthetic_root), "--split", "val",
            "--results", str(results_file), "--out", str(out)]
    proc = run_limited(argv)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f"dort {command}: error: [Errno 27] File too large" in proc.stderr
    assert_kept(out, before)


def write_big(writer: str, out) -> None:
    """Write more than LIMIT bytes to ``out`` with one of the project's writers."""
    if writer == "write_submission":  # also test --out and TrackerHook's out_file
        from dort_plugin.evaluation.submission import write_submission
        write_submission(out, {"meta": {}, "results": {"t": ["x" * 10000]}})
    elif writer == "atomic_write_json":  # also test --metrics-out and analyze's JSON
        from dort_plugin.utils.io import atomic_write_json
        atomic_write_json(out, {"m": "x" * 10000})
    elif writer == "save_info_cache":
        from dort_plugin.datasets.info_cache import save_info_cache
        save_info_cache(out, [], {"pad": "x" * 10000})
    elif writer == "atomic_torch_save":  # every checkpoint
        import torch

        from dort_plugin.engine.checkpoint import atomic_torch_save
        atomic_torch_save({"w": torch.zeros(10000)}, out)


WRITERS = ("atomic_torch_save", "atomic_write_json", "save_info_cache", "write_submission")
CHILD = """
import sys
from test_atomic_writes import write_big
for writer, out in zip(sys.argv[1::2], sys.argv[2::2]):
    try:
        write_big(writer, out)
        print(writer, "written")
    except OSError as err:
        print(writer, "OSError", err.errno)
"""


def test_each_writer_fails_without_touching_the_previous_file(tmp_path):
    import errno
    outs = {}
    for writer in WRITERS:
        outs[writer] = tmp_path / f"{writer}.out"
        outs[writer].write_text(json.dumps({"previous": writer}))
    before = {w: p.read_bytes() for w, p in outs.items()}
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(Path(__file__).parent)]), OMP_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", CHILD, *[a for w in WRITERS for a in (w, str(outs[w]))]],
                          env=env, capture_output=True, text=True, timeout=240, preexec_fn=limited)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split("\n")[:-1] == [f"{w} OSError {errno.EFBIG}" for w in WRITERS]
    for writer in WRITERS:
        assert_kept(outs[writer], before[writer])
        write_big(writer, outs[writer])  # the same write succeeds without the limit
        assert outs[writer].stat().st_size > LIMIT
        assert outs[writer].stat().st_mode & 0o777 == 0o666 & ~current_umask()  # not mkstemp's 0600


def current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
