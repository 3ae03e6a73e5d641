#!/usr/bin/env bash
# The recipe behind the shipped checkpoints, on a 2-core CPU: generate each training split, train
# Score-PA (and B-Global for chair), copy the exported EMA weights into checkpoints/.
#
# Each category runs a list of stages "BUDGET_MIN:LOG_STD_FRAC": a stage trains (or, after the
# first, resumes from runs/<cat>/last.pt) until the run's total wall time reaches BUDGET_MIN, with
# that share of training times drawn log-uniform in sigma_t (0 = the paper's uniform t). The
# cosine learning rate follows the fraction of the current budget, so each later stage is a warm
# restart. The shipped history (generator with part merging, official graph and instance labels,
# one job at a time with THREADS=2, the default here):
#   chair: one 44-min run on 4000 shapes, then 40 min more from its weights (train --init
#   checkpoints/chair.safetensors --optim.lr 5e-4 --time-budget-min 40, bf16 autocast); table: one 40-min run on 4000 shapes; lamp: one 15-min
#   run on 3000 shapes; all with log-std sampling (0.7).
# For a new category or data, a single stage "60:0.7" is the recipe we recommend.
# Rerun with RESUME=1 after a kill to continue the stage that was interrupted; without it a run
# starts over (--overwrite) in runs/<category>.
set -euo pipefail
if [ $# -gt 0 ]; then
  echo "usage: [CATEGORIES=...] [CHAIR_STAGES=...] [TABLE_STAGES=...] [STAGES=...] [THREADS=2] [RESUME=1] [BGLOBAL=0] $0 (settings are environment variables, not arguments)" >&2
  exit 2
fi
cd "$(dirname "$0")/.."
RESUME_FLAG=$([ "${RESUME:-0}" = 1 ] && echo --resume || echo --overwrite)
STEPS=${STEPS:-8000}  # an upper bound: the wall-time budget ends each run first on this CPU
THREAD_FLAG="--threads ${THREADS:-2}"
stages_for() {
  case "$1" in
    chair) echo "${CHAIR_STAGES:-44:0.7}" ;;
    table) echo "${TABLE_STAGES:-40:0.7}" ;;
    *) echo "${STAGES:-15:0.7}" ;;
  esac
}
for cat in ${CATEGORIES:-chair table lamp}; do
  data=data/generated/${cat}_train.h5
  [ -f "$data" ] || scorepa-viz data generate --category "$cat" --split train --num "${NUM:-$([ "$cat" = lamp ] && echo 3000 || echo 4000)}" --seed 0 --workers 2 --out "$data"
  first=1
  for stage in $(stages_for "$cat"); do
    budget=${stage%%:*}
    frac=${stage##*:}
    resume=--resume
    [ "$first" = 1 ] && resume=$RESUME_FLAG
    first=0
    scorepa-viz train --category "$cat" --data "$data" --out "runs/$cat" --steps "$STEPS" \
      --time-budget-min "$budget" --log-std-frac "$frac" --save-every 100 $resume $THREAD_FLAG
  done
  cp "runs/$cat/$cat.safetensors" "runs/$cat/$cat.json" checkpoints/
done
if [ "${BGLOBAL:-1}" = 1 ]; then
  scorepa-viz train --category chair --model bglobal --data data/generated/chair_train.h5 --out runs/chair_bglobal \
    --steps 2500 --time-budget-min "${BGLOBAL_BUDGET:-8}" --save-every 100 $RESUME_FLAG $THREAD_FLAG
  cp runs/chair_bglobal/chair_bglobal.safetensors runs/chair_bglobal/chair_bglobal.json checkpoints/
fi
