#!/usr/bin/env bash
# The CPU learning study of docs/results.md, step by step: data, training, evaluation,
# leaderboard. Run from the repository root after scripts/setup.sh. Each step can be rerun;
# training continues where it stopped with --resume. STEP selects one part (data, train, eval, board).
# The eval step scores the shipped checkpoints/; FROM_RUNS=1 scores this run's model-best.pt files instead.
set -euo pipefail
cd "$(dirname "$0")/.."
S=${SCENES_ROOT:-scenes}  # the real scenes the repository ships; SCENES_ROOT=DIR for your own copies
DATA=${DATA:-data/study}
RUNS=${RUNS:-runs/study}
RESULTS=${RESULTS:-results/study}
BENCH=manifests/benchmarks/heldout-300.json
MODELS=(causal-ssm-rgb-pixnav rgb-pixnav causal-ssm-rgbd-pixnav-gate)
STEP=${STEP:-all}
export PATH="$PWD/.venv/bin:$PATH"

if [[ $STEP == all || $STEP == data ]]; then
  # train: 64 procedural apartments and two of the real scenes; val: held-out scenes only
  pixnav-gen spec manifests/datasets/learning-study.json --out "$DATA" --scenes-root $S --resume  # --resume: starts fresh, or continues, or skips a finished split
  # the held-out benchmark is shipped; this is how it was made
  [[ -f $BENCH ]] || pixnav-bench make-benchmark --scenes procedural-v1:16:100000 --scenes $S/rendu_fireplace_room.glb \
    --scenes-root $S --episodes 300 --seed 6 --out $BENCH --id heldout-300
fi

if [[ $STEP == all || $STEP == train ]]; then
  for m in "${MODELS[@]}"; do
    epochs=8; [[ $m == *rgbd* ]] && epochs=4
    if [[ -f $RUNS/$m/state-last.pt ]]; then
      OMP_NUM_THREADS=1 pixnav-train --out "$RUNS/$m" --resume --cache
    else
      OMP_NUM_THREADS=1 pixnav-train --model "$m" --data "$DATA" --out "$RUNS/$m" --preset cpu-small \
        --epochs $epochs --cache --seed 6
    fi
  done
fi

if [[ $STEP == all || $STEP == eval ]]; then
  common=(--benchmark $BENCH --scenes-root $S --out "$RESULTS" --threads 1)
  for m in oracle random forward stop forward-stop; do pixnav-bench eval --model $m "${common[@]}"; done
  for m in "${MODELS[@]}"; do
    ckpt=checkpoints/$m.pt; [[ -n ${FROM_RUNS:-} ]] && ckpt=$RUNS/$m/model-best.pt
    pixnav-bench eval --model "$m" --checkpoint "$ckpt" "${common[@]}" --save-trajectories
    pixnav-bench eval --model "$m" --checkpoint "$ckpt" "${common[@]}" --shuffle-goals
  done
fi

if [[ $STEP == all || $STEP == board ]]; then
  pixnav-bench leaderboard --results "$RESULTS" --benchmark heldout-300 --format md --plot docs/results-leaderboard.png
fi
