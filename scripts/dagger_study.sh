#!/usr/bin/env bash
# DAgger study (issue 24, docs/dagger.md): DAgger with the oracle for causal-ssm-rgb-pixnav and
# causal-ssm-rgbd-pixnav-gate at cpu-small, from study v2's shipped checkpoints, on data/study-v2
# (pixnav-gen spec manifests/datasets/study-v2.json --out data/study-v2, the real scenes from the repository's scenes/;
# scripts/study_v2.sh STEP=data). Then the equal-compute control: the same checkpoint trained further
# on the original data alone for the DAgger run's CPU seconds, rollouts included (rounds.csv's last
# cpu_s_total). Both are evaluated on test-v2 (plain with twins, and same-scene-shuffle) with study
# v2's settings. Selection is on val loss only; nothing here reads test-v2 before STEP=eval.
#
# Budget: at most 3 CPU-hours per model, rollouts included (one thread: OMP_NUM_THREADS=1, --threads 1).
# The estimate uses these timings:
#   rollouts: 10 ms CPU a step (cpu-small causal-ssm-rgb-pixnav, 120 x 160 frames, lock-step batches of 8,
#             a procedural-v2 apartment: 283 steps in 2.8 CPU-s with scene and policy loading, on the
#             shared 2-core box, 2026-12-24); 19 ms with causal-ssm-rgbd-pixnav-gate in willow_garage_office
#             (219 steps in 4.2 CPU-s, its mesh load included). Counted here as 20 ms a step, 35 steps an
#             episode (the policy wanders longer than the oracle), plus 100 s of scene loading a round:
#             0.7 s an episode.
#   training: study v2's own metrics.csv (docs/results/*-metrics.csv, one thread): after the first epoch
#             (PNG decoding) 650 s an epoch of 4,500 train + 450 val episodes for RGB, 1,050 s for RGB-D
#             gate, i.e. 0.13 and 0.21 s an item; 0.17 s more an item the first time it is decoded.
#   causal-ssm-rgb-pixnav, 4 rounds x 1,200 episodes x 1 epoch: training 4 x 4,500 + 1,200 x (1+2+3+4)
#             = 30,000 items x 0.13 s + first decodes (9,300 x 0.17 s) = 5,500 s; rollouts 4 x (1,200 x 0.7
#             + 100) = 3,800 s; in all about 9,300 s = 2.6 CPU-hours.
#   causal-ssm-rgbd-pixnav-gate, 3 rounds x 1,200 episodes x 1 epoch: 20,700 items x 0.21 s + 8,100 x 0.17 s
#             = 5,700 s; rollouts 3 x 940 = 2,800 s; about 8,500 s = 2.4 CPU-hours.
#   rounds.csv records what each round really took; stop and rerun at will (--resume). Memory: --cache
#   keeps every decoded item (about 5 GB at the last round); NO_CACHE=1 decodes every epoch instead.
#
# STEP=dagger|control|eval|all (default all); MODEL=name runs one model. Every step can be rerun.
set -euo pipefail
cd "$(dirname "$0")/.."
S=${SCENES_ROOT:-scenes}  # the real scenes the repository ships; SCENES_ROOT=DIR for your own copies
DATA=${DATA:-data/study-v2}
RUNS=${RUNS:-runs/dagger}
RESULTS=${RESULTS:-results/dagger}
BENCH=manifests/benchmarks/test-v2.json
STEP=${STEP:-all}
export PATH="$PWD/.venv/bin:$PATH" OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
MODELS=(causal-ssm-rgb-pixnav causal-ssm-rgbd-pixnav-gate)
[[ -n ${MODEL:-} ]] && MODELS=("$MODEL")
cache=(); [[ -n ${NO_CACHE:-} ]] && cache=(--no-cache)

rounds_of() { [[ $1 == *rgbd* ]] && echo "${ROUNDS_RGBD:-3}" || echo "${ROUNDS:-4}"; }
# CPU-s of one epoch on the original 4,500 episodes, cached (the control's schedule is sized by it):
# RGB measured by the first control (800 CPU-s for 4 epochs, 2026-12-24); RGB-D gate scaled from it
# by study v2's gate / RGB epoch times (1,050 / 650 s). The first estimates (650, 1,050) were 3.4 x too high.
epoch_s_of() { [[ $1 == *rgbd* ]] && echo 323 || echo 200; }

for m in "${MODELS[@]}"; do
  run=$RUNS/$m
  control=$RUNS-control/$m
  if [[ $STEP == all || $STEP == dagger ]]; then
    if [[ -f $run/dagger.json ]]; then
      pixnav-train dagger --out "$run" --resume --rounds "$(rounds_of "$m")" --scenes-root "$S"
    else
      pixnav-train dagger --checkpoint "checkpoints/study-v2/$m.pt" --data "$DATA" --out "$run" \
        --scenes-root "$S" --rounds "$(rounds_of "$m")" --episodes-per-round "${EPISODES:-1200}" \
        --epochs-per-round "${EPOCHS:-1}" --beta "${BETA:-0.75}" --seed 13 --workers "${WORKERS:-1}" "${cache[@]}"
    fi
  fi
  if [[ $STEP == all || $STEP == control ]]; then
    # the DAgger run's CPU seconds, rollouts included; the cosine schedule spans about what they buy
    budget=$(python3 -c "import csv,sys; print(list(csv.DictReader(open(sys.argv[1])))[-1]['cpu_s_total'])" \
      "$run/rounds.csv")
    epochs=$(python3 -c "import sys; print(max(1, round(float(sys.argv[1]) / float(sys.argv[2]))))" "$budget" \
      "$(epoch_s_of "$m")")
    if [[ -f $control/state-last.pt ]]; then
      spent=$(python -c "import sys; from pathlib import Path; from pixnav_models.checkpoint import load_state
print(load_state(Path(sys.argv[1]) / 'state-last.pt').cpu_seconds)" "$control")
      python3 -c "import sys; sys.exit(float(sys.argv[1]) < float(sys.argv[2]))" "$spent" "$budget" ||
        pixnav-train --out "$control" --resume --cpu-budget "$budget" --cache
    else
      pixnav-train --init "checkpoints/study-v2/$m.pt" --data "$DATA" --out "$control" --epochs "$epochs" \
        --cpu-budget "$budget" --cache --seed 13
    fi
  fi
  if [[ $STEP == all || $STEP == eval ]]; then
    # study v2's settings: test-v2 plain (its twins roll out too) with trajectories, and same-scene-shuffle
    for kind in dagger control; do
      ckpt=$run/model-best.pt; [[ $kind == control ]] && ckpt=$control/model-best.pt
      out=$RESULTS/$kind
      common=(--benchmark $BENCH --scenes-root "$S" --out "$out" --threads 1)
      pixnav-bench eval --model "$m" --checkpoint "$ckpt" "${common[@]}" --save-trajectories
      pixnav-bench eval --model "$m" --checkpoint "$ckpt" "${common[@]}" --goal-control same-scene-shuffle
    done
  fi
done
