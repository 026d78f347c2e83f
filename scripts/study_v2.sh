#!/usr/bin/env bash
# Study v2 (issue 13), step by step: data, the test benchmark, training, evaluation, leaderboard.
# Train, val and test scenes are disjoint (manifests/datasets/study-v2.json): procedural apartments
# by seed range (train 0-63, val 100000-100015, test 200000-200015), real scenes by the split column
# of ../shared/scenes/SOURCES.md. model-best.pt is the epoch with the lowest *val* loss; nothing is
# selected on test-v2 except forward-stop's k (reported as an upper bound).
# Run from the repository root after scripts/setup.sh. STEP selects one part (data, bench, train, eval,
# board); each step can be rerun (training continues with --resume).
set -euo pipefail
cd "$(dirname "$0")/.."
S=${SCENES_ROOT:-../shared/scenes}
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
  [[ -f $BENCH ]] || pixnav-bench make-benchmark --scenes procedural:5:200000 \
    --scenes "$S/aws_small_house_nodoors.glb" --scenes "$S/tb3_house.glb" --scenes "$S/pal_home.glb" \
    --scenes-root "$S" --episodes 600 --seed 13 --twins --out $BENCH --id test-v2
fi
