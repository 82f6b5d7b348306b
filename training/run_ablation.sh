#!/usr/bin/env bash
# Equal-budget ablation (training/configs/ablation.toml): trains every variant (resumable: rerun to continue;
# a larger POSE_STEPS continues the existing runs, the learning rate is constant), then regenerates
# docs/results/eval.md with all of them next to the shipped runs/cpu model.
# Usage: [POSE_STEPS=800] [DISP_STEPS=1500] training/run_ablation.sh [--eval-only]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin}
CFG=training/configs/ablation.toml
POSE_STEPS=${POSE_STEPS:-800}
DISP_STEPS=${DISP_STEPS:-1500}
train() {
    local out=$1
    shift
    if [[ -f $out/done-$POSE_STEPS-$DISP_STEPS ]]; then return; fi
    "$BIN/s2m-train" "$CFG" --out "$out" --resume \
        --set "train.pose_steps=$POSE_STEPS" --set "train.disp_steps=$DISP_STEPS" "$@"
    touch "$out/done-$POSE_STEPS-$DISP_STEPS"
}
if [[ ${1:-} != --eval-only ]]; then
    train runs/abl_mlp --set 'pose.kind="mlp"' --set 'disp.kind="double_integration"'
    train runs/abl_transformer --set 'pose.kind="transformer"'
    train runs/abl_s2m
    train runs/abl_std_xattn --set 'pose.kind="s2m_std_xattn"' --set 'disp.kind="mlp"'
fi
"$BIN/s2m-eval" runs/cpu runs/abl_s2m runs/abl_std_xattn runs/abl_mlp runs/abl_transformer --reference 6 --out docs/results
