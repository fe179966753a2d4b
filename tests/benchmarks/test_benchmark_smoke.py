"""Every script in ``benchmarks/`` runs: ``python benchmarks/X.py --smoke`` exits 0 and prints its figures.

The scripts are found by glob, so a new benchmark without a ``--smoke`` mode fails here instead
of rotting unnoticed. Each runs as a subprocess on one thread in an empty temporary working
directory (the checkout comes first on ``PYTHONPATH``, the scripts find the configs from their own
path), and must leave that directory empty: smoke modes keep their data and outputs in temporary
directories of their own, never in a ``work_dirs/`` of the caller.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = sorted((ROOT / "benchmarks").glob("*.py"))

# A line each script prints only when it got to its figures (checked as substrings of stdout).
PRINTS = {
    "bench_detector_learning.py": ["detector   model", "bevdepth   trained", "pgd        trained",
                                   "figures written to"],
    "bench_dort_cost.py": ["local GFLOPs", "paper: 25.2 GFLOPs"],
    "bench_dort_motion.py": ["DORT (gt motion)", "schedules: detector 2 iterations"],
    "bench_eval.py": ["detection: devkit", "tracking: devkit", "max |diff|"],
    "paper_tables.py": ["Table 5 analog", "Fig. 5 analog", "Motion at test time", "holds at 2 SE",
                        "plus the training split of a 2-scene set the detectors trained on too",
                        "Table 5 analog on the val split of the extra scenes",
                        "refining from 3 frames", "[paper_tables] wrote"],
    "bench_train_step.py": ["RefineNet, forward + backward", "[bf16 autocast]", "data lost = 1 - compute / iter"],
    "bench_synth.py": ["samples/s of CPU time", "static-assumption triangulation depth error, moving objects: median",
                       "saved "],
    "probe_frustum_signal.py": ["depth at ", "ridge read-out of the BEV centre error", "Laplacian beta=1",
                                "velocity signal:"],
    "refinement_error.py": ["matched proposals on val", "centre error (m), proposal then each iteration",
                            "true speed bin (m/s)",
                            "proposal error bin"],
}
# Given their smoke mode on other branches; until those are merged they may lack it here.
OTHER_BRANCHES = {"bench_tracker.py", "bench_tracking.py"}


def _param(script: Path):
    marks = [pytest.mark.slow]
    if script.name in OTHER_BRANCHES and "--smoke" not in script.read_text():
        marks.append(pytest.mark.xfail(strict=False, reason="smoke mode added on another branch"))
    return pytest.param(script, id=script.stem, marks=marks)


def _env() -> dict:
    """One thread, and this checkout's packages first (not an installed copy's)."""
    return dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1",
                PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


def test_the_glob_finds_the_benchmarks():
    names = {s.name for s in SCRIPTS}
    assert set(PRINTS) <= names, set(PRINTS) - names


@pytest.mark.parametrize("script", [_param(s) for s in SCRIPTS])
def test_benchmark_smoke_mode_runs_and_prints_its_figures(script, tmp_path):
    proc = subprocess.run([sys.executable, str(script), "--smoke"], cwd=tmp_path, env=_env(), capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, f"{script.name} --smoke failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    expected = PRINTS.get(script.name, [])
    missing = [line for line in expected if line not in proc.stdout]
    assert not missing, f"{script.name} --smoke did not print {missing}:\n{proc.stdout[-3000:]}"
    assert proc.stdout.strip(), f"{script.name} --smoke printed nothing"
    assert not list(tmp_path.iterdir()), f"{script.name} --smoke left files in its working directory"


@pytest.mark.slow
def test_refinement_error_says_when_no_proposal_is_matched(tmp_path):
    # Nothing lies within a millimetre of a ground truth: the script must say so, not crash on empty tensors.
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "refinement_error.py"), "--smoke",
                           "--cfg-options", "model.assigner.max_distance=0.001"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600, env=_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "0 matched proposals on val" in proc.stdout and "nothing to measure" in proc.stdout, proc.stdout
    assert "centre error (m)" not in proc.stdout
