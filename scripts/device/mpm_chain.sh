#!/usr/bin/env bash
# The Newton MPM row's job, started by bg_start.sh in its own process session: generate (or resume)
# the MPM store, then train dignet-l on it and evaluate it on the test split, so one GPU visit
# yields the cross-domain table's Newton MPM row (`wam table --kind cross-domain` on the run).
#   STORE=/tmp/w/mpm.zarr RUN=/tmp/w/suite/runs/mpm-dignet-l bash scripts/device/mpm_chain.sh
# Knobs: MPM_DEVICE (cuda), MPM_SPACING (0.2), MPM_ENVS (36), MPM_EPISODES (196), MPM_SCOOPS (4),
# MPM_TRAIN (1: train and evaluate after the store is complete), MPM_TRAIN_EPOCHS (100; early
# stopping usually ends it sooner). 196 x 4 = 784 scoops, near the paper's 804 (662 train, 142
# test). The 520-scoop store of 2026-12-14 (sixth session) was made with the section walls of
# before that day's fix; its provenance differs, so it does not resume: start a new store.
set -euo pipefail
: "${STORE:?set STORE}" "${RUN:?set RUN}"
wam generate mpm --out "$STORE" --device "${MPM_DEVICE:-cuda}" --spacing "${MPM_SPACING:-0.2}" \
  --envs "${MPM_ENVS:-36}" --episodes "${MPM_EPISODES:-196}" --scoops "${MPM_SCOOPS:-4}" --seed 0
wam validate "$STORE"
wam inspect "$STORE"
if [ "${MPM_TRAIN:-1}" = 1 ]; then
  wam train --data "$STORE" --model dignet-l --out "$RUN" --epochs "${MPM_TRAIN_EPOCHS:-100}" --seed 0
  for split in val test; do wam evaluate "$RUN" --data "$STORE" --split "$split"; done
fi
