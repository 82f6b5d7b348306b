#!/usr/bin/env bash
# Every results file of the shipped model (models/default) in one command, no training: the held-out tables
# and figures (docs/results/eval.md: test split, fused and unfused root; docs/results/mirror/{test,val}: with
# and without the mirror average; docs/results/short_stream: short takes read inside their gait and padded; docs/results/stream_end/{test,val}:
# the takes' last frames read with their gait's continuation and at the window's edge), the
# real Moticon walks (docs/results/moticon: cadence against the files' step events, BVH of each reconstruction;
# also through the output chain, checked for pass, not written), the real-data odometry report (docs/odometry.md)
# and the two streaming sweeps (docs/results/streaming.md, docs/results/foot_lock.md). The baselines and
# ablations of the paper's Tables 1-3 are training/run_ablation.sh (it trains them: ~3.5 h).
# Needs the synthetic dataset (s2m-dataset; DATA=DIR, default datasets/synth_v13) and the shared data (SHARED=DIR,
# default ../shared). About 25 min on a 2-core CPU; each command's log goes to LOGS (default a temporary dir).
# Usage: [DATA=DIR] [SHARED=DIR] [MODEL=models/default] [LOGS=DIR] training/regen_results.sh
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin}
DATA=${DATA:-datasets/synth_v13}
SHARED=${SHARED:-../shared}
MODEL=${MODEL:-models/default}
LOGS=${LOGS:-$(mktemp -d)}
mkdir -p "$LOGS"
[ -f "$DATA/test.npz" ] || { echo "regen_results: $DATA/test.npz not found: build it with s2m-dataset (or DATA=DIR)" >&2; exit 2; }
[ -d "$SHARED/data" ] || { echo "regen_results: $SHARED/data not found (SHARED=DIR)" >&2; exit 2; }
[ -f "$MODEL/manifest.json" ] || { echo "regen_results: $MODEL/manifest.json not found (MODEL=DIR)" >&2; exit 2; }

step() {  # step NAME COMMAND...: run it with its log in LOGS, say where the log is on failure
    local name=$1; shift
    echo "regen_results: $name" >&2
    if ! "$@" > "$LOGS/$name.log" 2>&1; then
        echo "regen_results: $name failed; log: $LOGS/$name.log" >&2
        tail -5 "$LOGS/$name.log" >&2
        exit 1
    fi
}

step eval "$BIN/s2m-eval" "$MODEL" --split test --data "$DATA" --threads 1 --root-fusion both --out docs/results
step mirror_test "$BIN/s2m-eval" "$MODEL" --split test --data "$DATA" --threads 1 --mirror both --out docs/results/mirror/test
step mirror_val "$BIN/s2m-eval" "$MODEL" --split val --data "$DATA" --threads 1 --mirror both --out docs/results/mirror/val
step short_stream "$BIN/s2m-eval" "$MODEL" --split test --data "$DATA" --threads 1 --short-stream both --out docs/results/short_stream
step stream_end_test "$BIN/s2m-eval" "$MODEL" --split test --data "$DATA" --threads 1 --stream-end both --out docs/results/stream_end/test
step stream_end_val "$BIN/s2m-eval" "$MODEL" --split val --data "$DATA" --threads 1 --stream-end both --out docs/results/stream_end/val
WALKS=("$SHARED"/data/insole/moticon_opengo/*.txt)
step moticon "$BIN/s2m-eval" --moticon "${WALKS[@]}" --model "$MODEL" --out docs/results  # -> docs/results/moticon/
step moticon_finish "$BIN/s2m-eval" --moticon "${WALKS[@]}" --model "$MODEL" --finish --out "$LOGS"
step odometry "$BIN/python" -m edge.odometry_report --shared "$SHARED" --out docs/odometry.md
step streaming "$BIN/s2m-stream-sweep" "$MODEL" --data "$DATA" --limit 24 --steps 1,2,4 --hops 5 --lookaheads 0,5 \
    --precisions float,int8 --out docs/results/streaming.md
step foot_lock "$BIN/s2m-stream-sweep" "$MODEL" --data "$DATA" --limit 24 --steps 2 --hops 5 --lookaheads 5 \
    --precisions int8 --foot-lock --foot-lock-variant settle_s=0,body_share=0.5,max_correction_m=0.15 \
    --foot-lock-variant body_share=0.5 --foot-lock-variant max_correction_m=0.15 --out docs/results/foot_lock.md
echo "regen_results: done; logs in $LOGS" >&2
echo "regen_results: the real walks through the output chain (pass: cadence and step time within 5 %, no phantom strikes):" >&2
tail -1 "$LOGS/moticon_finish.log"
