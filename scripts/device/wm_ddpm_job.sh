#!/usr/bin/env bash
# One lent-GPU call (H100, 16 cores): the GPU tests, the ROI-10 MinSlope store, the proposal DDPM and a
# dignet-l world model trained for whatever the call has left. Results come back as one tar in parts.
#   CALL_S=560 bash scripts/device/wm_ddpm_job.sh          # on the device, $OUT set by the runner
# Keeps /tmp/w (stores, runs) and /tmp/keep (carried files) for the next call on the same warm machine.
set -u
source scripts/device_env.sh
CALL_S=${CALL_S:-560}; END=$(( $(date +%s) + CALL_S )); W=/tmp/w
mkdir -p "$W" /tmp/keep && cp -n .wcarry/part* .carry/* /tmp/keep/ 2>/dev/null
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/device.txt"
# GPU tests share the GPU with the DDPM while the CPU cores build the stores.
(timeout 240 python3 -m pytest -m gpu tests/train tests/plan -q -p no:cacheprovider > "$OUT/gpu_tests.txt" 2>&1;
 echo "rc $?" >> "$OUT/gpu_tests.txt") &
( [ -f "$W/store_roi10.done" ] || { taskset -c 0-10 wam generate minslope --out "$W/store_roi10" --episodes 340 \
    --workers 11 --seed 0 --roi 10 --no-progress && touch "$W/store_roi10.done"; } ) > "$OUT/store.log" 2>&1 &
STORE=$!
( [ -f "$W/ddpm/proposal.safetensors" ] || taskset -c 11-15 wam plan train-proposal --data simulate \
    --out "$W/ddpm" --workers 4 --device cuda ) > "$OUT/ddpm.log" 2>&1 &
DDPM=$!
wait $STORE; tail -2 "$OUT/store.log"
LEFT=$(( END - $(date +%s) - 55 ))
echo "training dignet-l for up to $LEFT s"
wam train --data "$W/store_roi10" --model dignet-l --out "$W/wm" --seed 0 --batch-size 32 \
  --time-budget-s "$LEFT" > "$OUT/train.log" 2>&1
tail -3 "$OUT/train.log"
for S in test val; do wam evaluate "$W/wm" --split $S --data "$W/store_roi10" > "$OUT/eval_$S.log" 2>&1; done
wait $DDPM; cat "$OUT/ddpm.log"
tar -cf /tmp/back.tar -C "$W" --exclude=optimizer.pt --exclude=transitions.npz wm ddpm
split -b 15000000 -d -a 1 /tmp/back.tar "$OUT/back.tar.part"
wait; cat "$OUT/gpu_tests.txt" | tail -5
