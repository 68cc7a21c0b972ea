#!/usr/bin/env bash
# The `cbil train` runs that make every prior `cbil report` lists as "not trained".
#
#   bash experiments/train_report_priors.sh            # all of them, one after the other (hours on 2 cores)
#   bash experiments/train_report_priors.sh circling_amp alignment_cbil   # only these
#   SMOKE=1 bash experiments/train_report_priors.sh    # each command for 4,096 agent-steps into /tmp: checks the flags
#
# Run from the repository root with the virtual environment active and the recordings in ../shared/data
# (DATA=... to point elsewhere). Each run exports its prior into cbil_taichi/priors/ under the name the
# report looks for (<prior>_<method>.npz, cbil_taichi/report/run.py: find_prior); the prior's .json
# records the command. Settings: those of the shipped priors of the same task (docs/priors.md,
# docs/imitation.md), with the discriminator of the shipped cbil priors (w_gp 50, 2 steps an iteration).
#
# The clustering ablation: in this implementation `--method amp` IS cbil without the cluster weights (the
# same discriminator, features and style map, every transition weighing 1), so the amp runs below are the
# ablation's "w/o" rows too. A separate <prior>_noclust.npz, if ever shipped (say, another seed), is used
# for the ablation instead.
#
# Alignment and aggregation learn from a segment of the recording (cbil_taichi/scenes/references.toml);
# `python -m cbil_taichi.report.references --write-segment ENTRY FILE` cuts it into a track file, whose
# last 20 % (the report's held-out block) `cbil train` keeps out of training.
set -euo pipefail

DATA=${DATA:-../shared/data}
PRIORS=cbil_taichi/priors
DISC='{"w_gp": 50, "steps_per_update": 2}'
ZF100="$DATA/trajectorytools_zebrafish100/test_trajectories.npy"
ALIGN_TEACHER='{"wall_turn": 2.0, "goal": 4.0, "wall_look": 2.5, "walls": 2.0, "cruise_speed_fraction": 0.0}'
AGG_TEACHER='{"cohesion": 2.0}'

run() {  # run NAME STEPS ARGS...: one training run, exported as cbil_taichi/priors/NAME.npz
    local name=$1 steps=$2
    shift 2
    if [[ -n "${SMOKE:-}" ]]; then
        local args=() prev=""
        for a in "$@"; do  # a short behaviour-cloning phase, one environment
            if [[ $prev == --clone-steps ]]; then a=20; fi
            if [[ $prev == --envs ]]; then a=1; fi
            args+=("$a")
            prev=$a
        done
        echo "== smoke: $name"
        rm -rf "/tmp/cbil_smoke_$name"
        cbil train "${args[@]}" --out "/tmp/cbil_smoke_$name" --steps 4096 --quiet
        return
    fi
    echo "== $name ($steps agent-steps)"
    cbil train "$@" --out "runs/report_$name" --steps "$steps" --threads 1 --quiet --export "$PRIORS/$name.npz"
}

segment() {  # segment ENTRY: the entry's reference segment as a track file, printed
    local file="runs/refs/$1.npy"
    python -m cbil_taichi.report.references --data "$DATA" --write-segment "$1" "$file" >/dev/null
    echo "$file"
}

circling_amp() {  # the shipped circling.npz's command with --method amp
    run circling_amp 6000000 --task circling --method amp --scene tuna_sea_cage --reference "$ZF100" \
        --residual-on rules --residual-params '{"wall_brake": 5, "wall_turn": 1.5}' --learning-rate 3e-5 \
        --anneal-lr --action-std 0.1 --bio-weight 0 --episode-seconds 6 --envs 8 --disc-params "$DISC"
}

alignment_method() {  # alignment.npz's warm start (cloned goal rules + kickstarting), with the style reward
    run "alignment_$1" 4000000 --task alignment --method "$1" --scene tuna_sea_cage --reference "$(segment alignment)" \
        --init-controller rules --teacher-params "$ALIGN_TEACHER" --clone-steps 1200 --teacher-coef 1 \
        --learning-rate 1e-4 --anneal-lr --envs 8 --disc-params "$DISC"
}

aggregation_method() {  # aggregation.npz's warm start (cloned Boids + kickstarting), with the style reward
    run "aggregation_$1" 4000000 --task aggregation --method "$1" --scene sardine_sea_cage \
        --reference "$(segment aggregation)" --init-controller boids --teacher-params "$AGG_TEACHER" \
        --clone-steps 1200 --teacher-coef 5 --learning-rate 1e-4 --anneal-lr --envs 8 --disc-params "$DISC"
}

alignment_cbil() { alignment_method cbil; }
alignment_amp() { alignment_method amp; }
aggregation_cbil() { aggregation_method cbil; }
aggregation_amp() { aggregation_method amp; }

JOBS=(circling_amp alignment_cbil alignment_amp aggregation_cbil aggregation_amp)
if [[ $# -gt 0 ]]; then JOBS=("$@"); fi
for job in "${JOBS[@]}"; do
    if ! declare -F "$job" >/dev/null; then
        echo "unknown job $job; choose from circling_amp alignment_cbil alignment_amp aggregation_cbil aggregation_amp" >&2
        exit 2
    fi
    "$job"
done
echo "done; regenerate the table with: cbil report --out report/ --data $DATA"
