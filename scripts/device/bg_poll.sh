#!/usr/bin/env bash
# Watches the jobs of scripts/device/bg_start.sh for up to $1 seconds (or until both have ended),
# printing their progress, then copies what they have produced so far into $OUT:
# runs.tar (the suite's run folders without weights, its logs and tables), mpm.tar.part* (the MPM
# store without its checkpoints), warpcache.tar.xz (Warp's compiled kernels, to carry next time) and
# logs.tar (at most 8 files come back from a call).
set -u
W=/tmp/w; LIMIT=${1:-540}; END=$(( $(date +%s) + LIMIT ))
alive() { pgrep -f "$1" > /dev/null; }
while [ "$(date +%s)" -lt "$END" ]; do
  alive "[m]pm_chain.sh" || alive "[g]pu_train_suite" || break
  sleep 30
  echo "--- $(( $(date +%s) - $(cat $W/started) )) s: $(nvidia-smi --query-gpu=utilization.gpu,memory.used --format=csv,noheader)"
  grep -h "scoop\|wrote\|epoch\|Error\|error" "$W/logs/mpm.log" 2>/dev/null | tail -2
  grep -h "start\|end " "$W/logs/suite.log" 2>/dev/null | tail -2
  tail -qn1 "$W"/suite/logs/train-*.log 2>/dev/null | tail -1
  # The small results every round, so a call stopped at its limit still brings them back.
  [ -d "$W/suite/runs" ] && tar -cf "$OUT/runs.tar" -C "$W" --exclude='*.safetensors' --exclude=optimizer.pt \
    --exclude='store_*' suite
done
tar -cf "$OUT/logs.tar" -C "$W" logs device.txt 2>/dev/null
[ -d "$W/suite" ] && tar -cf "$OUT/runs.tar" -C "$W" --exclude='*.safetensors' --exclude=optimizer.pt \
  --exclude='store_*' suite
if [ -d "$W/mpm.zarr" ]; then
  tar -cf /tmp/mpm.tar -C "$W" mpm.zarr && rm -f "$OUT"/mpm.tar.part* &&
    split -b 15000000 -d -a 1 /tmp/mpm.tar "$OUT/mpm.tar.part"
fi
[ -d /tmp/warpcache ] && tar -cf - -C /tmp warpcache | xz -T8 -3 > "$OUT/warpcache.tar.xz"
ls -la "$OUT"
