#!/usr/bin/env bash
# Mutation testing (mutmut 3) of the DORT core and the tracker's Kalman filter and life cycle.
#
#   scripts/mutation.sh [dort|tracker|all] [more mutmut mutant-name globs]
#   scripts/mutation.sh training     # re-check the refine head's survivors with its training tests
#
# The modules and the test files are set in pyproject.toml ([tool.mutmut]); mutmut copies the
# checkout into mutants/ and runs each mutant against the tests of that selection that execute the
# mutated function. One worker by default (MUTATION_JOBS), one thread per worker: the machine is
# shared. Needs the `mutation` extra: pip install -e '.[mutation]'.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python}
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
target=${1:-all}
shift || true
case "$target" in
  dort) names=("dort_plugin.models.roi_extractors.*" "dort_plugin.models.refine_heads.*"
              "dort_plugin.models.losses.laplacian_loss.*" "dort_plugin.models.coders.box_residual_coder.*") ;;
  tracker) names=("dort_plugin.tracking.motion_model.*" "dort_plugin.tracking.life_cycle.*") ;;
  all) names=() ;;
  training)
    # The three training tests are deselected in the main run (each mutant would cost ~10 s);
    # a surviving mutant of the head that they kill is reported here as killed.
    tests=(tests/models/test_refine_head.py::test_gradients_reach_the_head_and_training_reduces_the_loss
           tests/models/test_refine_head.py::test_flatten_pooling_reads_where_the_object_is_and_mean_pooling_cannot
           tests/models/test_refine_head.py::test_log_sigma_stays_bounded_when_residuals_fit_exactly)
    for name in $("$PY" -m mutmut results | awk '/refine_heads.*: survived/ {sub(":", "", $1); print $1}'); do
      if (cd mutants && MUTANT_UNDER_TEST="$name" timeout 300 "$PY" -m pytest -x -q -p no:cacheprovider \
            "${tests[@]}" >/dev/null 2>&1); then
        echo "survived  $name"
      else
        echo "killed    $name"
      fi
    done
    exit 0 ;;
  *) echo "usage: $0 [dort|tracker|all|training] [mutant-name globs]" >&2; exit 2 ;;
esac
"$PY" -m mutmut run --max-children "${MUTATION_JOBS:-1}" "${names[@]}" "$@"
"$PY" -m mutmut results
