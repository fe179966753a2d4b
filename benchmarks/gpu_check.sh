#!/usr/bin/env bash
# GPU check (at most 8 minutes on one GPU): the suite's model tests on CUDA (the `device` fixture
# of tests/conftest.py adds cuda when a GPU is present, and the AMP test runs there), then the
# paper's r50 configs at 256x704 on synthetic data (benchmarks/gpu_check.py): training
# iterations/s, peak memory, inference latency of BEVDepth and of DORT at 30 and 100 objects,
# voxel-pooling time.
#
#   bash benchmarks/gpu_check.sh            # on a machine with a GPU
#   bash benchmarks/gpu_check.sh --dry-run  # anywhere: the same steps on the CPU at tiny sizes
#                                           # (one model test file; tests/benchmarks runs this)
# PYTHON selects the interpreter (default: python).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python}
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"

if [[ "${1:-}" == "--dry-run" ]]; then
    tests=(tests/models/test_bevdepth.py)
    check_args=(--dry-run)
    test_limit=120; check_limit=120
else
    if ! "$PYTHON" -c "import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)"; then
        echo "gpu_check: no CUDA device visible to torch (use --dry-run to check the script on the CPU)" >&2
        exit 2
    fi
    "$PYTHON" -c "import torch; print('device:', torch.cuda.get_device_name(0))"
    tests=(tests/models tests/engine/test_amp.py)  # the model tests and the runner's float16 AMP
    check_args=()
    test_limit=240; check_limit=240
fi

echo "== model tests (${tests[*]})"
timeout "$test_limit" "$PYTHON" -m pytest -q -p no:cacheprovider "${tests[@]}"
echo "== r50 throughput and latency"
timeout "$check_limit" "$PYTHON" benchmarks/gpu_check.py "${check_args[@]}"
