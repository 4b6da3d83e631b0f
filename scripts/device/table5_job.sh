#!/usr/bin/env bash
# The lent-GPU call after scripts/device/wm_ddpm_job.sh (same warm machine): the per-decision benchmark
# and Table V (five policies, 32 test piles) with the world model and DDPM it trained.
#   CALL_S=400 bash scripts/device/table5_job.sh
set -u
source scripts/device_env.sh
CALL_S=${CALL_S:-400}; END=$(( $(date +%s) + CALL_S )); W=/tmp/w
mkdir -p /tmp/keep && cp -n .wcarry/part* .carry/* /tmp/keep/ 2>/dev/null
[ -f "$W/wm/model.safetensors" ] && [ -f "$W/ddpm/proposal.safetensors" ] || { echo "no $W/wm or $W/ddpm"; exit 2; }
for P in wam geometric-wm; do
  timeout 60 wam bench plan --policy $P --proposal "$W/ddpm" --world-model "$W/wm" --device cuda \
    --decisions 100 >> "$OUT/bench_plan.txt" 2>&1
done
# --time-budget stops new episodes; the ones already queued still run, so the hard stop comes later.
HARD=$(( END - $(date +%s) - 15 )); LEFT=$(( HARD - 70 ))
timeout "$HARD" wam plan evaluate --policies wam,diffusion-direct,geometric-wm,geometric-heuristic,sac --episodes 32 \
  --out "$W/t5" --proposal "$W/ddpm" --world-model "$W/wm" --sac /tmp/keep/sac_final.zip --workers 15 \
  --device cuda --time-budget "$LEFT" > "$OUT/evaluate.log" 2>&1
echo "evaluate rc $?"; tail -15 "$OUT/evaluate.log"
tar -czf "$OUT/t5.tgz" -C "$W" t5
