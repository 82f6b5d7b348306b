#!/usr/bin/env bash
# The paper's comparisons (issue 4) at one equal budget, then the results tables: Table 1 (pose: ours vs
# w/o insole MHA vs MLP and Transformer regression), Table 2 (displacement: ours = IMU-only transformer vs
# double integration, MLP, only pressure, pressure + IMU, w/o cumsum loss) and Table 3 (ours vs only pressure
# vs only IMU, per category incl. dance). Every variant is training/configs/ablation.toml with one override and
# POSE_STEPS pose / DISP_STEPS displacement steps (batch 64, constant learning rate), the budget of the shipped
# model runs/cpu. Resumable: rerun to continue; a larger budget continues the existing runs.
# Ours is runs/cpu itself (training/configs/cpu.toml): ablation.toml differs from it only in validation and
# checkpoint intervals and time caps, none of which touch the training trajectory (an earlier runs/abl_s2m
# reproduced runs/cpu's validation figures at steps 1000 and 2000 bit for bit), so one run serves both.
# The displacement-only variants share ours' pose checkpoints (copied from runs/cpu), so their rows differ
# in the displacement model alone.
# Table 3's input ablations are diffusion runs too (~45 min each here), so they get their own, smaller budget
# TABLE3_STEPS, and ours is runs/abl_s2m trained to the same budget; all three are evaluated at their latest
# checkpoint into docs/results/table3/.
# Usage: [POSE_STEPS=5560] [DISP_STEPS=5000] [TABLE3_STEPS=2000] training/run_ablation.sh [--eval-only] [--skip-table3]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin}
CFG=training/configs/ablation.toml
POSE_STEPS=${POSE_STEPS:-5560}
DISP_STEPS=${DISP_STEPS:-5000}
TABLE3_STEPS=${TABLE3_STEPS:-2000}
EVAL_ONLY=0
TABLE3=1
for arg in "$@"; do
    case $arg in
        --eval-only) EVAL_ONLY=1 ;;
        --skip-table3) TABLE3=0 ;;
        *) echo "run_ablation.sh: unknown argument $arg (expected --eval-only, --skip-table3)" >&2; exit 2 ;;
    esac
done
train_with() {
    local cfg=$1 out=$2
    shift 2
    if [[ -f $out/done-$POSE_STEPS-$DISP_STEPS ]]; then return; fi
    "$BIN/s2m-train" "$cfg" --out "$out" --resume \
        --set "train.pose_steps=$POSE_STEPS" --set "train.disp_steps=$DISP_STEPS" \
        --set train.pose_time_limit_s=1e9 --set train.disp_time_limit_s=1e9 "$@"
    touch "$out/done-$POSE_STEPS-$DISP_STEPS"
}
train() { train_with "$CFG" "$@"; }
train_table3() {  # a pose-only run at the Table 3 budget
    local out=$1
    shift
    if [[ -f $out/done-table3-$TABLE3_STEPS ]]; then return; fi
    "$BIN/s2m-train" "$CFG" --out "$out" --resume --set "train.pose_steps=$TABLE3_STEPS" \
        --set train.pose_time_limit_s=1e9 --set 'train.stages=["pose"]' "$@"
    touch "$out/done-table3-$TABLE3_STEPS"
}
train_disp() {  # a displacement variant on ours' pose model
    local out=$1
    shift
    mkdir -p "$out"
    cp -p runs/cpu/pose.pt runs/cpu/pose_best.pt "$out/"
    train "$out" --set 'train.stages=["disp"]' "$@"
}
RUNS=(runs/abl_std_xattn runs/abl_mlp runs/abl_transformer
      runs/abl_disp_pressure runs/abl_disp_pressure_imu runs/abl_disp_nocumsum)
if [[ $EVAL_ONLY == 0 ]]; then
    train runs/abl_transformer --set 'pose.kind="transformer"'
    train runs/abl_mlp --set 'pose.kind="mlp"' --set 'disp.kind="double_integration"'
    train_with training/configs/cpu.toml runs/cpu
    train runs/abl_std_xattn --set 'pose.kind="s2m_std_xattn"' --set 'disp.kind="mlp"'
    train_disp runs/abl_disp_pressure --set 'disp.inputs="pressure"'
    train_disp runs/abl_disp_pressure_imu --set 'disp.inputs="pressure_imu"'
    train_disp runs/abl_disp_nocumsum --set 'disp.cumsum_weight=0.0'
    if [[ $TABLE3 == 1 ]]; then
        train_table3 runs/abl_s2m
        train_table3 runs/abl_pose_pressure --set 'pose.inputs="pressure"'
        train_table3 runs/abl_pose_imu --set 'pose.inputs="imu"'
    fi
fi
# K = 2 DDIM steps for both diffusion models: the best K on the validation split (docs/results/ablation.md:
# s2m-eval runs/cpu --split val --steps K for K = 1, 2, 4, 8) and the runtime's K.
"$BIN/s2m-eval" runs/cpu "${RUNS[@]}" --steps 2 --reference 6 --out docs/results
if [[ $TABLE3 == 1 ]]; then
    "$BIN/s2m-eval" runs/abl_s2m runs/abl_pose_pressure runs/abl_pose_imu --steps 2 --checkpoint latest \
        --out docs/results/table3
fi
