#!/usr/bin/env bash
# The recipe behind the shipped checkpoints, on a 2-core CPU: generate each training split, train
# Score-PA (and B-Global for chair), copy the exported EMA weights into checkpoints/.
# Each training run is resumable: rerun this script and pass RESUME=1 to continue after a kill.
set -euo pipefail
cd "$(dirname "$0")/.."
BUDGET=${BUDGET:-32}   # wall-time minutes per Score-PA category
STEPS=${STEPS:-5000}
RESUME_FLAG=$([ "${RESUME:-0}" = 1 ] && echo --resume || echo --no-resume)
for cat in ${CATEGORIES:-chair table lamp}; do
  data=data/generated/${cat}_train.h5
  [ -f "$data" ] || scorepa-viz data generate --category "$cat" --split train --num "${NUM:-6000}" --seed 0 --workers 2 --out "$data"
  scorepa-viz train --category "$cat" --data "$data" --out "runs/$cat" --steps "$STEPS" --time-budget-min "$BUDGET" $RESUME_FLAG
  cp "runs/$cat/$cat.safetensors" "runs/$cat/$cat.json" checkpoints/
done
if [ "${BGLOBAL:-1}" = 1 ]; then
  scorepa-viz train --category chair --model bglobal --data data/generated/chair_train.h5 --out runs/chair_bglobal \
    --steps 2500 --time-budget-min "${BGLOBAL_BUDGET:-8}" $RESUME_FLAG
  cp runs/chair_bglobal/chair_bglobal.safetensors runs/chair_bglobal/chair_bglobal.json checkpoints/
fi
