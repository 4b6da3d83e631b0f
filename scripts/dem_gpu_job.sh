#!/usr/bin/env bash
# The Warp-DEM row on one GPU (H100): a store of >= 1,500 scoops on sections of >= 30k spheres
# (radius 0.1 m), many piles per launch, then dignet-l trained and evaluated on it.
#   bash scripts/dem_gpu_job.sh [OUT_DIR]
# Every phase resumes: a call that runs out of its time budget leaves a store (complete episode
# batches), a run folder (complete epochs); the next call goes on from there. The store is trained
# on only once it holds every episode. TOTAL_S (default 540 s) bounds one call: generation gets what
# the bench left, training what is left less 90 s for the evaluation.
# Knobs (env vars): EPISODES (192), SCOOPS (8), ENVS (16), RADIUS (0.1), SECTION (12), SETTLE (1.5),
#   SEED (0), TOTAL_S (540).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-${OUT:-out/dem_gpu}}"
EPISODES="${EPISODES:-192}"; SCOOPS="${SCOOPS:-8}"; ENVS="${ENVS:-16}"; RADIUS="${RADIUS:-0.1}"
SECTION="${SECTION:-12}"; SETTLE="${SETTLE:-1.5}"; SEED="${SEED:-0}"
TOTAL_S="${TOTAL_S:-540}"
mkdir -p "$OUT"
export WARP_CACHE_PATH="${WARP_CACHE_PATH:-$HOME/.cache/wam/warp}"
export PYTHONPATH="$PWD/src${PYTHONPATH:+:$PYTHONPATH}"
STORE="$OUT/dem.zarr"
# 0) speed, once: one pile, then ENVS piles in one launch (particle-steps/s, aggregate scoops/s).
if [ ! -s "$OUT/bench.txt" ]; then
  nvidia-smi --query-gpu=name,memory.total --format=csv | tee "$OUT/bench.txt" || true
  for E in 1 "$ENVS"; do
    python -m wam.cli.main bench dem --device cuda --radius "$RADIUS" --envs "$E" --section "$SECTION" \
      --settle "$SETTLE" 2>&1 | grep -v '^Module' | tee -a "$OUT/bench.txt"
  done
fi
# 1) the store, resumed at the first episode batch not yet stored.
have() { python -c "from wam.schemas.store import SampleStore as S; print(len(S.open('$STORE')))" 2>/dev/null || echo 0; }
want=$((EPISODES * SCOOPS))
if [ "$(have)" -lt "$want" ]; then
  left=$((TOTAL_S - SECONDS))
  if [ "$left" -lt 60 ]; then echo "rerun this script to generate the store"; exit 0; fi
  timeout --signal=INT "$left" python -m wam.cli.main generate dem --out "$STORE" --device cuda \
    --radius "$RADIUS" --episodes "$EPISODES" --scoops "$SCOOPS" --envs "$ENVS" --section "$SECTION" \
    --settle "$SETTLE" --seed "$SEED" --no-progress 2>&1 | grep -v '^Module' | tee -a "$OUT/generate.log" || true
  n="$(have)"
  echo "dem store: $n of $want scoops" | tee -a "$OUT/generate.log"
  if [ "$n" -lt "$want" ]; then echo "rerun this script to continue the store"; exit 0; fi
fi
python -m wam.cli.main validate "$STORE" 2>&1 | tee "$OUT/validate.txt"
if [ "$((TOTAL_S - 90 - SECONDS))" -lt 60 ]; then echo "store complete; rerun this script to train"; exit 0; fi
# 2) dignet-l on it (resumes its run folder), then the test split with the model-free baselines.
python -m wam.cli.main train --data "$STORE" --model dignet-l --out "$OUT/dignet-l" --device cuda \
  --time-budget-s "$((TOTAL_S - 90 - SECONDS))" 2>&1 | tee -a "$OUT/train.log"
python -m wam.cli.main evaluate "$OUT/dignet-l" --device cuda --png "$OUT/dignet-l/prediction.png" \
  2>&1 | tee "$OUT/evaluate.txt"
