#!/usr/bin/env bash
# CI: the base install as a user makes it (no test extra, so the newest numpy) runs every
# subcommand once on a tiny synthetic dataset: synth, create-infos, train (2 iterations), test,
# eval (detection and tracking), track, vis. Fails on the first error.
#
# Environment: PYTHON (interpreter for the venv, default python3, >= 3.10), DORT_BASE_VENV (where
# the venv lives, default a fresh temporary folder, removed afterwards), DORT_SMOKE_DIR (where the
# data and outputs go, default a temporary folder, removed afterwards).
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
started=$SECONDS
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
venv="${DORT_BASE_VENV:-$scratch/venv}"
work="${DORT_SMOKE_DIR:-$scratch/smoke}"
mkdir -p "$work"

if [ ! -x "$venv/bin/python" ]; then
    "${PYTHON:-python3}" -m venv "$venv"
fi
# torch first (the CPU build), then the project with no extras; a copy, not an editable install,
# so that only what the package declares is there.
"$venv/bin/python" -m pip install --progress-bar off -q "torch==2.13.0"
"$venv/bin/python" -m pip install --progress-bar off -q --upgrade "$repo"
"$venv/bin/python" -c 'import numpy; print(f"ci_base_smoke: numpy {numpy.__version__}")'

dort="$venv/bin/dort"
# Outside the checkout: the installed package must be what runs, not the source tree.
cd "$work"
data="$work/data"
cfg="$repo/configs/bevdepth/bevdepth_r18_synthetic.py"
size="(112,192)"
opts=(train_dataloader.dataset.root="$data" test_dataloader.dataset.root="$data"
      val_dataloader.dataset.root="$data" "train_dataloader.dataset.pipeline.2.final_dim=$size"
      "test_dataloader.dataset.pipeline.1.final_dim=$size" "val_dataloader.dataset.pipeline.1.final_dim=$size"
      train_dataloader.num_workers=0 train_cfg.max_iters=2 train_cfg.val_interval=0)

step() { echo "ci_base_smoke: dort $*" >&2; "$dort" "$@"; }
step registry list model > /dev/null
step synth --out "$data" --scenes 2 --samples-per-scene 3 --width 192 --height 112 --quiet
step create-infos --root "$data" --version v1.0-trainval > /dev/null
step train "$cfg" --work-dir "$work/train" --device cpu --no-progress --cfg-options "${opts[@]}"
step test "$cfg" "$work/train/latest.pth" --work-dir "$work/train" --device cpu --no-progress --track \
    --out "$work/det.json" --track-out "$work/trk.json" --metrics-out "$work/metrics.json" \
    --cfg-options "${opts[@]}" > /dev/null
step eval --root "$data" --results "$work/det.json" --out "$work/eval_det.json" > /dev/null
step eval --root "$data" --results "$work/trk.json" --tracking --out "$work/eval_trk.json" > /dev/null
step track --root "$data" --results "$work/det.json" --out "$work/tracked.json"
step vis --root "$data" --split val --results "$work/det.json" --score-thr 0 --out "$work/sample.png"
step vis --root "$data" --split val --scene --out "$work/scene.png"
for f in det.json trk.json metrics.json eval_det.json eval_trk.json tracked.json sample.png scene.png; do
    [ -s "$work/$f" ] || { echo "ci_base_smoke: $f was not written" >&2; exit 1; }
done
echo "ci_base_smoke: passed in $((SECONDS - started)) s"
