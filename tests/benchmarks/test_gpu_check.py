"""``benchmarks/gpu_check.sh --dry-run``: the GPU check's steps on the CPU at tiny sizes, so that the
script a GPU session runs cannot rot while no GPU is around."""
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_gpu_check_dry_run_runs_every_step():
    env = dict(os.environ, PYTHON=sys.executable, OMP_NUM_THREADS="1")
    proc = subprocess.run(["bash", str(REPO / "benchmarks" / "gpu_check.sh"), "--dry-run"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = proc.stdout
    assert "== model tests" in out and " passed" in out
    for row in ("BEVDepth training, batch 1", "BEVDepth inference, batch 1", "voxel pooling",
                "DORT inference, 2 objects", "DORT inference, 3 objects"):
        assert row in out, out
