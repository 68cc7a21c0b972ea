#!/usr/bin/env bash
# The open-tank priors: cbil and task-only, 2 seeds each, the ring grid's setting (random-walk clone, ring MVAE
# for the style reward, D on latents and motion features, 1.5 M steps), on the training block of tracktor's
# 5-zebrafish recording (frames 0-9000 of trajectories.txt: the zebrafish_open_tank scene names the blocks).
# Writes runs/open_<TAG>_<method>_s<seed>/. Environment: TAG (default motion), RUNS, STYLE_INPUT, THREADS,
# CBIL_DATA, as experiments/train_ring_priors.sh.
set -u
cd "$(dirname "$0")/.."
. .venv/bin/activate
REF=${CBIL_DATA:-../shared/data}/tracktor_zebrafish5/trajectories.txt
TAG=${TAG:-motion}
STYLE_INPUT=${STYLE_INPUT:-latents+motion}
RUNS=${RUNS:-"cbil:0 cbil:1 task:0 task:1"}
COMMON=(--threads "${THREADS:-2}" --task none --scene zebrafish_open_tank --init-controller random_walk --teacher-params '{"wall_look": 0.0555}' --steps "${STEPS:-1500000}" --quiet ${EXTRA:-})
for run in $RUNS; do
  m=${run%%:*}; s=${run##*:}
  out=runs/open_${TAG}_${m}_s$s
  if [ "$m" = task ]; then
    python -m cbil_taichi.cli train --method task "${COMMON[@]}" --seed "$s" --out "$out" > "$out.log" 2>&1
  else
    python -m cbil_taichi.cli train --method "$m" --reference "$REF" --mvae runs/mvae_ring.npz --style-input "$STYLE_INPUT" \
      "${COMMON[@]}" --seed "$s" --out "$out" > "$out.log" 2>&1
  fi
  echo "$out done: $(tail -n 3 "$out.log" | head -n 1)"
done
echo all done
