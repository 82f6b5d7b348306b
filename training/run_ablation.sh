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
# Table 3 (full model vs only pressure vs only IMU vs w/o insole MHA) is four more diffusion runs (~45 min each
# at the full budget here), so they get their own, smaller budget TABLE3_STEPS (pose stage only; ours is
# trained again to the same budget as runs/t3_full); all four are evaluated at their latest checkpoint into
# docs/results/table3/.
# The dataset is the default of s2m-dataset and the configs (s2m.data.DEFAULT_DATASET_DIR; build it first) or
# DATA=DIR for another one (the evaluation reads it from the runs' configs).
# Usage: [DATA=DIR] [POSE_STEPS=5560] [DISP_STEPS=5000] [TABLE3_STEPS=2000] training/run_ablation.sh [--eval-only]
#        [--skip-table3 | --table3-only]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin}
CFG=training/configs/ablation.toml
POSE_STEPS=${POSE_STEPS:-5560}
DISP_STEPS=${DISP_STEPS:-5000}
TABLE3_STEPS=${TABLE3_STEPS:-2000}
DATA_SET=()
if [[ -n ${DATA:-} ]]; then DATA_SET=(--set "data.dir=\"$DATA\""); fi
EVAL_ONLY=0
TABLE3=1
TABLES12=1
for arg in "$@"; do
    case $arg in
        --eval-only) EVAL_ONLY=1 ;;
        --skip-table3) TABLE3=0 ;;
        --table3-only) TABLES12=0 ;;
        *) echo "run_ablation.sh: unknown argument $arg (expected --eval-only, --skip-table3, --table3-only)" >&2; exit 2 ;;
    esac
done
train_with() {
    local cfg=$1 out=$2
    shift 2
    if [[ -f $out/done-$POSE_STEPS-$DISP_STEPS ]]; then return; fi
    "$BIN/s2m-train" "$cfg" --out "$out" --resume \
        --set "train.pose_steps=$POSE_STEPS" --set "train.disp_steps=$DISP_STEPS" \
        --set train.pose_time_limit_s=1e9 --set train.disp_time_limit_s=1e9 "${DATA_SET[@]}" "$@"
    touch "$out/done-$POSE_STEPS-$DISP_STEPS"
}
train() { train_with "$CFG" "$@"; }
train_table3() {  # a pose-only run at the Table 3 budget
    local out=$1
    shift
    if [[ -f $out/done-table3-$TABLE3_STEPS ]]; then return; fi
    "$BIN/s2m-train" "$CFG" --out "$out" --resume --set "train.pose_steps=$TABLE3_STEPS" \
        --set train.pose_time_limit_s=1e9 --set 'train.stages=["pose"]' "${DATA_SET[@]}" "$@"
    touch "$out/done-table3-$TABLE3_STEPS"
}
train_disp() {  # a displacement variant on the pose model of run $1 (so that rows differ in displacement only)
    local pose_run=$1 out=$2
    shift 2
    mkdir -p "$out"
    cp -p "$pose_run/pose.pt" "$pose_run/pose_best.pt" "$out/"
    train "$out" --set 'train.stages=["disp"]' "$@"
}
RUNS=(runs/abl_std_xattn runs/abl_mlp runs/abl_transformer
      runs/abl_disp_pressure runs/abl_disp_pressure_imu runs/abl_disp_nocumsum)
if [[ $EVAL_ONLY == 0 && $TABLES12 == 1 ]]; then
    train runs/abl_transformer --set 'pose.kind="transformer"'
    train runs/abl_mlp --set 'pose.kind="mlp"' --set 'disp.kind="double_integration"'
    train_with training/configs/cpu.toml runs/cpu
    train runs/abl_std_xattn --set 'pose.kind="s2m_std_xattn"' --set 'disp.kind="mlp"'
    train_disp runs/cpu runs/abl_disp_pressure --set 'disp.inputs="pressure"'
    train_disp runs/cpu runs/abl_disp_pressure_imu --set 'disp.inputs="pressure_imu"'
    train_disp runs/cpu runs/abl_disp_nocumsum --set 'disp.cumsum_weight=0.0'
fi
if [[ $EVAL_ONLY == 0 && $TABLE3 == 1 ]]; then
    train_table3 runs/t3_full
    train_table3 runs/t3_pressure --set 'pose.inputs="pressure"'
    train_table3 runs/t3_imu --set 'pose.inputs="imu"'
    train_table3 runs/t3_std_xattn --set 'pose.kind="s2m_std_xattn"'
    # Table 2 once more at this budget, with every row of the paper: the displacement variants on runs/t3_full's
    # pose model, each with a cosine learning-rate decay (the last checkpoint is then as good as the best one,
    # no selection on the small validation split), and Combined (displacement inside the diffusion state) as a
    # pose run of the same budget and schedule as the Table 3 runs.
    cosine=(--set 'train.lr_schedule="cosine"')
    train_disp runs/t3_full runs/t2_imu "${cosine[@]}"
    train_disp runs/t3_full runs/t2_mlp --set 'disp.kind="mlp"' "${cosine[@]}"
    train_disp runs/t3_full runs/t2_double_integration --set 'disp.kind="double_integration"'
    train_disp runs/t3_full runs/t2_pressure --set 'disp.inputs="pressure"' "${cosine[@]}"
    train_disp runs/t3_full runs/t2_pressure_imu --set 'disp.inputs="pressure_imu"' "${cosine[@]}"
    train_disp runs/t3_full runs/t2_nocumsum --set 'disp.cumsum_weight=0.0' "${cosine[@]}"
    train_table3 runs/t2_combined --set pose.combined_disp=true
    for seed in 1 2; do  # the seed spread of the two contenders, ours vs the MLP
        train_disp runs/t3_full "runs/t2s_transformer_seed$seed" --set train.seed=$seed "${cosine[@]}"
        train_disp runs/t3_full "runs/t2s_mlp_seed$seed" --set 'disp.kind="mlp"' --set train.seed=$seed "${cosine[@]}"
    done
fi
# K = 2 DDIM steps for both diffusion models: the best K on the validation split (docs/results/ablation.md:
# s2m-eval runs/cpu --split val --steps K for K = 1, 2, 4, 8) and the runtime's K.
if [[ $TABLES12 == 1 ]]; then
    "$BIN/s2m-eval" runs/cpu "${RUNS[@]}" --steps 2 --reference 6 --out docs/results
fi
if [[ $TABLE3 == 1 ]]; then
    "$BIN/s2m-eval" runs/t3_full runs/t3_pressure runs/t3_imu runs/t3_std_xattn --steps 2 --checkpoint latest \
        --out docs/results/table3
    "$BIN/s2m-eval" runs/t2_imu runs/t2_mlp runs/t2_double_integration runs/t2_pressure runs/t2_pressure_imu \
        runs/t2_nocumsum runs/t2_combined --steps 2 --checkpoint latest --out docs/results/table2
    "$BIN/s2m-eval" runs/t2_imu runs/t2_mlp runs/t2s_transformer_seed1 runs/t2s_mlp_seed1 \
        runs/t2s_transformer_seed2 runs/t2s_mlp_seed2 --steps 2 --checkpoint latest --out docs/results/table2_seeds
fi
