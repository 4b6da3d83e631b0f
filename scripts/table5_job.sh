#!/usr/bin/env bash
# Table V job (issue 6): train the proposal DDPM and SAC, then run the five policies' closed loops on
# the 32 MinSlope test configurations. For one GPU machine with ~16 CPU cores.
#
# Time-boxed and resumable: every stage writes its progress to $OUT and a rerun continues where the
# last call stopped (proposal: transitions cache + final weights; SAC: checkpoint + replay buffer every
# 25k steps; evaluation: one line per finished episode in episodes.jsonl). Each call stops starting new
# work after $BUDGET_S seconds, so run it as many times as needed:
#
#   WM_RUN=runs/dignet-l OUT=runs/table5 BUDGET_S=540 bash scripts/table5_job.sh
#
# Environment:
#   WM_RUN     trained world-model run directory (required for wam and geometric-wm)
#   OUT        output root (default runs/table5)
#   BUDGET_S   seconds this call may spend (default 540)
#   WORKERS    episode processes (default: CPU count - 1; one core is left to SAC training)
#   SAC_STEPS  SAC environment interactions (default 300000, the paper's)
#   POLICIES   comma-separated policies (default all five)
set -euo pipefail

OUT=${OUT:-runs/table5}
BUDGET_S=${BUDGET_S:-540}
SAC_STEPS=${SAC_STEPS:-300000}
NCPU=$(nproc)
WORKERS=${WORKERS:-$(( NCPU > 2 ? NCPU - 1 : 1 ))}
POLICIES=${POLICIES:-diffusion-direct,wam,geometric-heuristic,geometric-wm,sac}
START=$(date +%s)
left() { echo $(( BUDGET_S - ($(date +%s) - START) )); }
mkdir -p "$OUT"
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

if [[ -z "${WM_RUN:-}" && "$POLICIES" == *wm* || -z "${WM_RUN:-}" && "$POLICIES" == *wam* ]]; then
  echo "table5_job: set WM_RUN to a trained world-model run (wam plan evaluate needs --world-model)" >&2
  exit 2
fi

# 1. Proposal model: simulate behaviour episodes on the training configurations, then train.
if [[ ! -f "$OUT/proposal/proposal.safetensors" ]]; then
  echo "== proposal model ($(left) s left)"
  wam plan train-proposal --data simulate --out "$OUT/proposal" --workers "$WORKERS" --device auto \
    2>&1 | tee -a "$OUT/proposal.log"
fi

# 2. SAC in the background on one core + the GPU, until its budget or its final checkpoint.
SAC_PID=""
if [[ "$POLICIES" == *sac* && ! -f "$OUT/sac/sac_final.zip" ]]; then
  echo "== SAC training in the background ($(left) s left)"
  wam plan train-sac --out "$OUT/sac" --steps "$SAC_STEPS" --device auto --time-budget "$(( $(left) - 30 ))" \
    >> "$OUT/sac.log" 2>&1 &
  SAC_PID=$!
fi

# 3. The closed loops of every policy that has its models (SAC once its final checkpoint exists).
EVAL_POLICIES=$(echo "$POLICIES" | tr ',' '\n' | grep -v '^sac$' | paste -sd, -)
if [[ -n "$EVAL_POLICIES" && $(left) -gt 60 ]]; then
  echo "== closed loops: $EVAL_POLICIES ($(left) s left)"
  wam plan evaluate --policies "$EVAL_POLICIES" --episodes 32 --out "$OUT/eval" --proposal "$OUT/proposal" \
    ${WM_RUN:+--world-model "$WM_RUN"} --workers "$(( WORKERS > 1 ? WORKERS - 1 : 1 ))" --device auto \
    --time-budget "$(( $(left) - 45 ))" 2>&1 | tee -a "$OUT/eval.log" || true
fi
if [[ -n "$SAC_PID" ]]; then wait "$SAC_PID" || true; fi
if [[ "$POLICIES" == *sac* && -f "$OUT/sac/sac_final.zip" && $(left) -gt 60 ]]; then
  echo "== closed loops: sac ($(left) s left)"
  wam plan evaluate --policies sac --episodes 32 --out "$OUT/eval" --sac "$OUT/sac" --workers "$WORKERS" \
    --device auto --time-budget "$(( $(left) - 30 ))" 2>&1 | tee -a "$OUT/eval.log" || true
fi

# 4. Table V over everything finished so far (all policies in one table; exits 0 once complete).
wam plan evaluate --policies "$POLICIES" --episodes 32 --out "$OUT/eval" --proposal "$OUT/proposal" \
  ${WM_RUN:+--world-model "$WM_RUN"} --sac "$OUT/sac" --workers 1 --time-budget 0 || status=$?
status=${status:-0}
if [[ $status -eq 0 ]]; then echo "table5_job: complete: $OUT/eval/table5.md"; else
  echo "table5_job: not complete yet (rerun to resume): $OUT/eval/table5.md"; fi
exit "$status"
