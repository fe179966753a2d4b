"""Reading the runner's ``log.jsonl``: the training scalars of one run, as curves over iterations.

The runner appends one JSON record per line (``event`` ``'train'`` every ``logger.interval``
iterations, plus ``'val'``, ``'resume'``, ``'stopped'`` ...). A work dir trained twice holds
both runs one after the other; a resumed run continues the iteration count. The curves are those
of the last run: a ``'train'`` record whose ``iter`` does not grow starts a new run (the earlier
records are dropped), and a resume drops the records past the iteration it resumed from.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

NOT_CURVES = ("event", "epoch", "iter")


def log_path(work_dir_or_file) -> Path:
    """``WORK_DIR/log.jsonl``, or the file itself when given one."""
    path = Path(work_dir_or_file)
    path = path / "log.jsonl" if path.is_dir() else path
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no training log (log.jsonl) here")
    return path


def read_train_log(work_dir_or_file) -> dict:
    """The scalar curves of the last training run logged in a work dir.

    Args:
        work_dir_or_file: a work dir holding ``log.jsonl``, or the file.

    Returns:
        ``{key: (iters, values)}`` (two lists of equal length, iterations increasing) for every
        numeric key of the ``'train'`` records (``loss``, ``loss_*``, ``lr``, ``grad_norm``, ...).

    Raises:
        FileNotFoundError: there is no log.
        ValueError: a line is not a JSON object (the message names the file and line).
    """
    path = log_path(work_dir_or_file)
    records = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}:{number}: not a JSON record ({e.msg})") from None
        if not isinstance(record, dict):
            raise ValueError(f"{path}:{number}: expected a JSON object, got {type(record).__name__}")
        event = record.get("event")
        if event == "resume":
            records = [r for r in records if r["iter"] <= record.get("iter", math.inf)]
        elif event == "train" and isinstance(record.get("iter"), (int, float)):
            if records and record["iter"] <= records[-1]["iter"]:
                records = []  # a new run appended to the same log
            records.append(record)
    curves = {}
    for record in records:
        for key, value in record.items():
            if key in NOT_CURVES or isinstance(value, bool) or not isinstance(value, (int, float)):
                continue
            iters, values = curves.setdefault(key, ([], []))
            iters.append(record["iter"])
            values.append(float(value))
    return curves


def default_keys(curves_per_run) -> list:
    """The loss keys (``loss`` first, then ``loss_*`` in name order) found in any run."""
    keys = {k for curves in curves_per_run for k in curves if k == "loss" or k.startswith("loss_")}
    return sorted(keys, key=lambda k: (k != "loss", k))
