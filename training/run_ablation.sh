#!/usr/bin/env bash
# The paper's comparisons (issue 4) at one equal budget, then the results tables: Table 1 (pose: ours vs
# w/o insole MHA vs MLP and Transformer regression), Table 2 (displacement: ours = IMU-only transformer vs
# double integration, MLP, only pressure, pressure + IMU, w/o cumsum loss) and Table 3 (ours vs only pressure
# vs only IMU, per category incl. dance). Every variant is training/configs/ablation.toml with one override and
# POSE_STEPS pose / DISP_STEPS displacement steps (batch 64, constant learning rate), the budget of the shipped
# model runs/cpu. Resumable: rerun to continue; a larger budget continues the existing runs.
# The displacement-only variants share ours' pose checkpoints (copied from runs/abl_s2m), so their rows differ
# in the displacement model alone.
# Usage: [POSE_STEPS=5560] [DISP_STEPS=5000] training/run_ablation.sh [--eval-only] [--skip-table3]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin}
CFG=training/configs/ablation.toml
POSE_STEPS=${POSE_STEPS:-5560}
DISP_STEPS=${DISP_STEPS:-5000}
EVAL_ONLY=0
TABLE3=1
for arg in "$@"; do
    case $arg in
        --eval-only) EVAL_ONLY=1 ;;
        --skip-table3) TABLE3=0 ;;
        *) echo "run_ablation.sh: unknown argument $arg (expected --eval-only, --skip-table3)" >&2; exit 2 ;;
    esac
done
train() {
    local out=$1
    shift
    if [[ -f $out/done-$POSE_STEPS-$DISP_STEPS ]]; then return; fi
    "$BIN/s2m-train" "$CFG" --out "$out" --resume \
        --set "train.pose_steps=$POSE_STEPS" --set "train.disp_steps=$DISP_STEPS" "$@"
    touch "$out/done-$POSE_STEPS-$DISP_STEPS"
}
train_disp() {  # a displacement variant on ours' pose model
    local out=$1
    shift
    mkdir -p "$out"
    cp -p runs/abl_s2m/pose.pt runs/abl_s2m/pose_best.pt "$out/"
    train "$out" --set 'train.stages=["disp"]' "$@"
}
RUNS=(runs/abl_s2m runs/abl_std_xattn runs/abl_mlp runs/abl_transformer
      runs/abl_disp_pressure runs/abl_disp_pressure_imu runs/abl_disp_nocumsum)
if [[ $TABLE3 == 1 ]]; then RUNS+=(runs/abl_pose_pressure runs/abl_pose_imu); fi
if [[ $EVAL_ONLY == 0 ]]; then
    train runs/abl_transformer --set 'pose.kind="transformer"'
    train runs/abl_mlp --set 'pose.kind="mlp"' --set 'disp.kind="double_integration"'
    train runs/abl_s2m
    train runs/abl_std_xattn --set 'pose.kind="s2m_std_xattn"' --set 'disp.kind="mlp"'
    train_disp runs/abl_disp_pressure --set 'disp.inputs="pressure"'
    train_disp runs/abl_disp_pressure_imu --set 'disp.inputs="pressure_imu"'
    train_disp runs/abl_disp_nocumsum --set 'disp.cumsum_weight=0.0'
    if [[ $TABLE3 == 1 ]]; then
        train runs/abl_pose_pressure --set 'pose.inputs="pressure"' --set 'train.stages=["pose"]'
        train runs/abl_pose_imu --set 'pose.inputs="imu"' --set 'train.stages=["pose"]'
    fi
fi
"$BIN/s2m-eval" runs/cpu "${RUNS[@]}" --reference 6 --out docs/results
