#!/usr/bin/env bash
# The Newton-MPM dataset job for one GPU (H100): >= 500 scoops at 0.1 m spacing, many piles per model.
#   bash scripts/mpm_gpu_job.sh [OUT_DIR]
# Writes OUT_DIR/mpm.zarr (resumes when it exists), the bench figures and the validation report.
# Knobs (env vars): EPISODES (default 104), SCOOPS (6), ENVS (16), SPACING (0.1), SEED (0).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-${OUT:-out/mpm_gpu}}"
EPISODES="${EPISODES:-104}"
SCOOPS="${SCOOPS:-6}"
ENVS="${ENVS:-16}"
SPACING="${SPACING:-0.1}"
SEED="${SEED:-0}"
mkdir -p "$OUT"
export WARP_CACHE_PATH="${WARP_CACHE_PATH:-$HOME/.cache/wam/warp}"
python -c "import warp as wp; wp.init(); print('warp devices:', wp.get_devices())"
nvidia-smi --query-gpu=name,memory.total --format=csv || true
# 0) the presets as used (with their cohesion) at the dataset's spacing: the repose tables in
#    wam.datagen.mpm.materials were measured at 0.2 m on the CPU; finer spacing changes them.
python -m wam.datagen.mpm.calibrate --presets --spacing "$SPACING" --device cuda 2>&1 | tee "$OUT/calibrate.txt"
# 1) speed: one pile, then many piles in one model (aggregate scoops/s).
for E in 1 "$ENVS"; do
  python -m wam.cli.main bench mpm --device cuda --spacing "$SPACING" --envs "$E" 2>&1 | tee -a "$OUT/bench.txt"
done
# 2) the dataset (checkpointed after every scoop: rerun the script to resume).
python -m wam.cli.main generate mpm --out "$OUT/mpm.zarr" --device cuda --spacing "$SPACING" \
  --episodes "$EPISODES" --scoops "$SCOOPS" --envs "$ENVS" --seed "$SEED" 2>&1 | tee -a "$OUT/generate.log"
# 3) the store must validate.
python -m wam.cli.main validate "$OUT/mpm.zarr" 2>&1 | tee "$OUT/validate.txt"
