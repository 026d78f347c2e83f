#!/usr/bin/env bash
# Issue 25 item 5: the built-in agents and every study-v2 checkpoint on test-v2-pixnav (PixNav's own sampler:
# manifests/benchmarks/test-v2-pixnav.json) under PixNav's success rule (Euclidean < 1 m at the robot's height,
# PixNav's SPL), one thread each, two lanes; results in docs/results/pixnav-protocol/. Their test-v2 rows are
# in docs/results/study-v2/. No twins (SR and SPL only). scripts/pixnav_protocol_tables.py prints the table.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH" OMP_NUM_THREADS=1
OUT=${OUT:-docs/results/pixnav-protocol}
common=(--benchmark manifests/benchmarks/test-v2-pixnav.json --out "$OUT" --threads 1 --no-twins --success-rule pixnav)
jobs=()
for a in oracle random forward stop forward-stop; do jobs+=("--model $a"); done
for c in checkpoints/study-v2/*.pt; do m=$(basename "$c" .pt); jobs+=("--model $m --checkpoint $c"); done
printf '%s\n' "${jobs[@]}" | xargs -P "${LANES:-2}" -I{} bash -c "pixnav-bench eval {} ${common[*]} > /dev/null"
