#!/usr/bin/env bash
# The recipe behind the shipped checkpoints, on a 2-core CPU: generate each category's training data,
# train the part-attention score net (and B-Global for chair), copy the exported EMA weights into
# checkpoints/.
#
# Data: 6000 shapes of the compositional generator (free combinations of slots) pooled with 3000 of
# the v1-v3 families, both seed 0, under runs/quality/ (benchmarks/quality.py makes and reuses the
# same grammar file). Training: ModelConfig net=attention (4 layers, 4 heads, relative-position bias),
# one run of BUDGET minutes with one cosine learning rate from LR down to 2e-5, validation on 8
# grammar shapes every 1500 steps. Each checkpoint's JSON holds the exact commands of its history
# (the chair: a 20-min benchmarks/quality.py run, then 85 min more from its weights at lr 5e-4; the
# lamp: one 80-min run; the table: one 75-min run, BUDGET=75).
#
# A run saves resumable state every 250 steps: after a kill, RESUME=1 continues it (same budget,
# same schedule) instead of starting over with --overwrite. One job at a time, with both cores.
set -euo pipefail
if [ $# -gt 0 ]; then
  echo "usage: [CATEGORIES=...] [BUDGET=80] [LR=1e-3] [THREADS=2] [RESUME=1] [BGLOBAL=0] $0 (settings are environment variables, not arguments)" >&2
  exit 2
fi
cd "$(dirname "$0")/.."
RESUME_FLAG=$([ "${RESUME:-0}" = 1 ] && echo --resume || echo --overwrite)
THREAD_FLAG="--threads ${THREADS:-2}"
mkdir -p runs/quality
for cat in ${CATEGORIES:-chair table lamp}; do
  grammar=runs/quality/${cat}_train_6000.h5
  families=runs/quality/${cat}_train_families_3000.h5
  [ -f "$grammar" ] || scorepa-viz data generate --category "$cat" --split train --num 6000 --seed 0 --workers 2 --out "$grammar"
  [ -f "$families" ] || scorepa-viz data generate --category "$cat" --generator families --split train --num 3000 \
    --seed 0 --workers 2 --out "$families"
  scorepa-viz train --category "$cat" --data "$grammar,$families" --out "runs/long/${cat}_attention" \
    --score-net.net attention --time-budget-min "${BUDGET:-80}" --steps 1000000 --optim.lr "${LR:-1e-3}" \
    --val-every 1500 --val-shapes 8 --save-every 250 $RESUME_FLAG $THREAD_FLAG
  cp "runs/long/${cat}_attention/$cat.safetensors" "runs/long/${cat}_attention/$cat.json" checkpoints/
done
if [ "${BGLOBAL:-1}" = 1 ]; then
  scorepa-viz train --category chair --model bglobal --data runs/quality/chair_train_6000.h5 --out runs/chair_bglobal \
    --steps 2500 --time-budget-min "${BGLOBAL_BUDGET:-8}" --save-every 100 $RESUME_FLAG $THREAD_FLAG
  cp runs/chair_bglobal/chair_bglobal.safetensors runs/chair_bglobal/chair_bglobal.json checkpoints/
fi
