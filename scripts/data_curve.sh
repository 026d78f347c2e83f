#!/usr/bin/env bash
# The data curve of issue 24: causal-ssm-rgb-pixnav trained by BC, with study v2's recipe
# (cpu-small, 8 epochs, --cache, seed 13, selection on val loss), on 1,500 and 13,500 train
# episodes of study v2's train scenes; the 4,500-episode point is study v2's shipped checkpoint.
# Each is then evaluated on test-v2 (plain, twins) with the study's settings.
# STEP=data|train|eval|all, N=1k5|13k5 (default both). Every step can be rerun (--resume).
set -euo pipefail
cd "$(dirname "$0")/.."
S=${SCENES_ROOT:-scenes}  # the real scenes the repository ships; SCENES_ROOT=DIR for your own copies
RUNS=${RUNS:-runs/data-curve}
RESULTS=${RESULTS:-results/data-curve}
STEP=${STEP:-all}
SIZES=(1k5 13k5); [[ -n ${N:-} ]] && SIZES=("$N")
export PATH="$PWD/.venv/bin:$PATH" OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
M=causal-ssm-rgb-pixnav
for n in "${SIZES[@]}"; do
  data=data/study-v2-train-$n
  if [[ $STEP == all || $STEP == data ]]; then
    pixnav-gen spec manifests/datasets/study-v2-train-$n.json --out "$data" --scenes-root "$S" \
      --workers "${WORKERS:-1}" --resume
  fi
  if [[ $STEP == all || $STEP == train ]]; then
    if [[ -f $RUNS/$n/state-last.pt ]]; then
      pixnav-train --out "$RUNS/$n" --resume --cache
    else
      pixnav-train --model $M --data "$data" --out "$RUNS/$n" --preset cpu-small --epochs 8 --cache --seed 13
    fi
  fi
  if [[ $STEP == all || $STEP == eval ]]; then
    pixnav-bench eval --model $M --checkpoint "${CKPT_DIR:-checkpoints/study-v2/data-curve}/$M-$n.pt" \
      --benchmark manifests/benchmarks/test-v2.json --scenes-root "$S" --out "$RESULTS" --threads 1
  fi
done
