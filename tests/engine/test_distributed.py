"""A 2-process torchrun (DDP, gloo) run and a 1-process run with the same global batch follow the
same loss curve."""
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent

CONFIG = """
custom_imports = dict(imports=['toy_components'])
model = dict(type='ToyRegressor', dropout=0.0)
train_dataloader = dict(batch_size={batch_size}, num_workers=0,
                        sampler=dict(type='DefaultSampler', shuffle=True),
                        dataset=dict(type='ToyRegressionDataset', num_samples=16))
optim_wrapper = dict(optimizer=dict(type='AdamW', lr=1e-2, weight_decay=1e-2))
train_cfg = dict(max_epochs=3)
default_hooks = dict(logger=dict(interval=1))
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def train(tmp_path, nproc, batch_size):
    cfg = tmp_path / f"toy_{nproc}.py"
    cfg.write_text(CONFIG.format(batch_size=batch_size))
    work = tmp_path / f"work_{nproc}"
    env = dict(os.environ, PYTHONPATH=f"{HERE}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
               OMP_NUM_THREADS="1")
    launcher = [sys.executable, "-m", "torch.distributed.run", f"--nproc_per_node={nproc}",
                f"--master_port={free_port()}", "--module"] if nproc > 1 else [sys.executable, "-m"]
    cmd = launcher + ["dort_plugin.cli", "train", str(cfg), "--work-dir", str(work), "--no-progress"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    records = [json.loads(line) for line in open(work / "log.jsonl")]
    return [r["loss"] for r in records if r.get("event") == "train"]


@pytest.mark.slow
def test_two_process_ddp_matches_single_process_with_same_global_batch(tmp_path):
    single = train(tmp_path, 1, batch_size=4)
    ddp = train(tmp_path, 2, batch_size=2)
    assert len(single) == len(ddp) == 12
    for a, b in zip(single, ddp):
        assert b == pytest.approx(a, rel=1e-4, abs=1e-5)
    assert single[-1] < single[0]  # and it learns
