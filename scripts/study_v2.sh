#!/usr/bin/env bash
# Study v2 (issue 13), step by step: data, the test benchmark, training, evaluation, leaderboard.
# Train, val and test scenes are disjoint (manifests/datasets/study-v2.json): procedural apartments
# by seed range (train 0-63, val 100000-100015, test 200000-200015), real scenes by the split column
# of scenes/ATTRIBUTION.md. model-best.pt is the epoch with the lowest *val* loss; nothing is
# selected on test-v2 except forward-stop's k (reported as an upper bound).
# Run from the repository root after scripts/setup.sh. STEP selects one part (data, bench, train, eval,
# board); each step can be rerun (training continues with --resume).
set -euo pipefail
cd "$(dirname "$0")/.."
S=${SCENES_ROOT:-scenes}  # the real scenes the repository ships; SCENES_ROOT=DIR for your own copies
DATA=${DATA:-data/study-v2}
RUNS=${RUNS:-runs/study-v2}
RESULTS=${RESULTS:-results/study-v2}
BENCH=manifests/benchmarks/test-v2.json
STEP=${STEP:-all}
export PATH="$PWD/.venv/bin:$PATH" OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}

if [[ $STEP == all || $STEP == data ]]; then
  pixnav-gen spec manifests/datasets/study-v2.json --out "$DATA" --scenes-root "$S" --resume
fi

if [[ $STEP == all || $STEP == bench ]]; then
  # test-v2: test scenes only (five of the test split's procedural seeds and the three real test
  # homes), 600 episodes, 200 per difficulty, with twin goals. The sampler spreads each difficulty
  # evenly over the 8 scenes, so 3/8 of the episodes are real when every home supplies every
  # difficulty; the slack above 1/3 covers a home that gives up a difficulty (its share goes to
  # the other scenes; the file's notes name it).
  [[ -f $BENCH ]] || pixnav-bench make-benchmark --scenes procedural-v2:5:200000 \
    --scenes "$S/aws_small_house_nodoors.glb" --scenes "$S/tb3_house.glb" --scenes "$S/pal_home.glb" \
    --scenes-root "$S" --episodes 600 --seed 13 --twins --out $BENCH --id test-v2
fi

MODELS=(rgb-pixnav rgbd-pixnav ssm-rgb-pixnav causal-ssm-rgb-pixnav ssm-rgbd-pixnav causal-ssm-rgbd-pixnav
        causal-ssm-rgbd-pixnav-gate causal-ssm-rgb-pixnav-nomamba causal-lstm-rgb-pixnav)
# MODEL=name runs one of them (two at a time on two cores: one thread each)
[[ -n ${MODEL:-} ]] && MODELS=("$MODEL")

if [[ $STEP == all || $STEP == train ]]; then
  # cpu-small, selected on val loss only; the learning study's budgets (8 epochs RGB, 4 RGB-D)
  # kept each model under 2 CPU-hours on 4,500 episodes. Stop and rerun at will: --resume.
  for m in "${MODELS[@]}"; do
    epochs=8; [[ $m == *rgbd* ]] && epochs=4
    if [[ -f $RUNS/$m/state-last.pt ]]; then
      pixnav-train --out "$RUNS/$m" --resume --cache
    else
      pixnav-train --model "$m" --data "$DATA" --out "$RUNS/$m" --preset cpu-small --epochs $epochs --cache --seed 13
    fi
  done
fi

if [[ $STEP == all || $STEP == eval ]]; then
  # plain, same-scene-shuffle and cross-scene-shuffle for every model; the built-in agents once
  common=(--benchmark $BENCH --scenes-root "$S" --out "$RESULTS" --threads 1)
  if [[ -z ${MODEL:-} ]]; then
    for a in oracle random forward stop forward-stop; do pixnav-bench eval --model $a "${common[@]}"; done
  fi
  for m in "${MODELS[@]}"; do
    ckpt=${CKPT_DIR:-checkpoints/study-v2}/$m.pt
    pixnav-bench eval --model "$m" --checkpoint "$ckpt" "${common[@]}" --save-trajectories
    for c in same-scene-shuffle cross-scene-shuffle; do
      pixnav-bench eval --model "$m" --checkpoint "$ckpt" "${common[@]}" --goal-control $c
    done
  done
fi

if [[ $STEP == all || $STEP == board ]]; then
  pixnav-bench leaderboard --results "$RESULTS" --benchmark test-v2 --format md --plot docs/results-leaderboard.png
fi
