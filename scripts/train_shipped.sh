#!/usr/bin/env bash
# The recipe behind the shipped checkpoints, on a 2-core CPU: generate each training split, train
# Score-PA (and B-Global for chair), copy the exported EMA weights into checkpoints/.
# Each training run is resumable: rerun this script and pass RESUME=1 to continue after a kill.
set -euo pipefail
cd "$(dirname "$0")/.."
# Wall-time minutes per Score-PA category. The shipped checkpoints: chair ran 32 min, then was
# resumed with a 60 min budget (a warm restart of the cosine schedule); table and lamp ran 22 min,
# then were resumed with a 37 min budget (BUDGET=37 RESUME=1), with THREADS=1 while other jobs shared the machine.
BUDGET=${BUDGET:-22}
STEPS=${STEPS:-8000}  # an upper bound: the wall-time budget ends each run first on this CPU
RESUME_FLAG=$([ "${RESUME:-0}" = 1 ] && echo --resume || echo --no-resume)
# Two OpenMP threads stall badly when anything else runs on a 2-core machine; THREADS=1 trades peak speed for steadiness.
THREAD_FLAG=${THREADS:+--threads $THREADS}
for cat in ${CATEGORIES:-chair table lamp}; do
  data=data/generated/${cat}_train.h5
  [ -f "$data" ] || scorepa-viz data generate --category "$cat" --split train --num "${NUM:-6000}" --seed 0 --workers 2 --out "$data"
  budget=$BUDGET
  [ "$cat" = chair ] && budget=${CHAIR_BUDGET:-60}
  scorepa-viz train --category "$cat" --data "$data" --out "runs/$cat" --steps "$STEPS" --time-budget-min "$budget" --save-every 100 $RESUME_FLAG $THREAD_FLAG
  cp "runs/$cat/$cat.safetensors" "runs/$cat/$cat.json" checkpoints/
done
if [ "${BGLOBAL:-1}" = 1 ]; then
  scorepa-viz train --category chair --model bglobal --data data/generated/chair_train.h5 --out runs/chair_bglobal \
    --steps 2500 --time-budget-min "${BGLOBAL_BUDGET:-8}" --save-every 100 $RESUME_FLAG $THREAD_FLAG
  cp runs/chair_bglobal/chair_bglobal.safetensors runs/chair_bglobal/chair_bglobal.json checkpoints/
fi
