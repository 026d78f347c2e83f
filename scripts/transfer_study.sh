#!/usr/bin/env bash
# The procedural-transfer study of docs/procedural.md (issue 12): train causal-ssm-rgb-pixnav at
# cpu-small on procedural apartments only (no real scene), then score it on held-out procedural
# apartments and on the real *val* scenes of scenes/ATTRIBUTION.md (never the test ones).
# STEP selects one part (data, bench, train, eval, all); PROCGEN=v1 runs the same study on the
# previous generator for the before/after comparison. Each step can be rerun; training resumes.
set -euo pipefail
cd "$(dirname "$0")/.."
S=${SCENES_ROOT:-scenes}  # the real scenes the repository ships; SCENES_ROOT=DIR for your own copies
PROCGEN=${PROCGEN:-v2}
DATA=${DATA:-data/transfer-$PROCGEN}
RUNS=${RUNS:-runs/transfer-$PROCGEN}
RESULTS=${RESULTS:-docs/results/transfer}
EPISODES=${EPISODES:-3000}
EPOCHS=${EPOCHS:-5}
MODEL=causal-ssm-rgb-pixnav
STEP=${STEP:-all}
export PATH="$PWD/.venv/bin:$PATH"
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
PROC=procedural-$PROCGEN
BENCH_PROC=manifests/benchmarks/transfer-procedural-$PROCGEN-150.json
BENCH_REAL=manifests/benchmarks/transfer-real-val-150.json

if [[ $STEP == all || $STEP == data ]]; then
  # train: 48 apartments; val (checkpoint selection): 8 other apartments, procedural too; plan 1 as
  # the study was made (30 and 3 shards: the first 30 and 3 apartments hold episodes)
  pixnav-gen --episodes "$EPISODES" --scenes $PROC:48:0 --out "$DATA" --split train --seed 12 --workers 1 --plan-version 1 --resume
  pixnav-gen --episodes 300 --scenes $PROC:8:100000 --out "$DATA" --split val --seed 12 --workers 1 --plan-version 1 --resume
fi

if [[ $STEP == all || $STEP == bench ]]; then
  # held-out apartments (seeds no training or selection saw), and the two real val scenes
  # (the fireplace room has no hard pairs: its share goes to the bookstore)
  [[ -f $BENCH_PROC ]] || pixnav-bench make-benchmark --scenes $PROC:16:300000 --episodes 150 --seed 0 \
    --out "$BENCH_PROC" --id "transfer-procedural-$PROCGEN-150"
  [[ -f $BENCH_REAL ]] || pixnav-bench make-benchmark --scenes $S/rendu_fireplace_room.glb --scenes $S/aws_bookstore.glb \
    --scenes-root $S --episodes 150 --seed 0 --out "$BENCH_REAL" --id transfer-real-val-150
fi

if [[ $STEP == all || $STEP == train ]]; then
  if [[ -f $RUNS/$MODEL/state-last.pt ]]; then
    pixnav-train --out "$RUNS/$MODEL" --resume --cache
  else
    pixnav-train --model $MODEL --data "$DATA" --out "$RUNS/$MODEL" --preset cpu-small --epochs "$EPOCHS" --cache --seed 12
  fi
fi

if [[ $STEP == all || $STEP == eval ]]; then
  ckpt=${CKPT:-$RUNS/$MODEL/model-best.pt}
  for b in "$BENCH_PROC" "$BENCH_REAL"; do
    common=(--benchmark "$b" --scenes-root $S --out "$RESULTS" --threads 1)
    pixnav-bench eval --model forward-stop "${common[@]}"
    pixnav-bench eval --model $MODEL --checkpoint "$ckpt" "${common[@]}"
  done
fi
