#!/bin/bash
#SBATCH --job-name=dosverify-shard
#SBATCH --array=0-3
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=02:00:00
#SBATCH --output=dosverify-shard-%A_%a.out
#
# Sharded certification of a dosverify model with a Slurm job array (README, "Sharding (Slurm)").
# On the login node:
#
#   bash examples/slurm/certify.sbatch submit MODEL.json DIR
#
# submits, chained by --dependency=afterok:
#   1. the plan job (C1–C3):  dosverify certify MODEL --plan -o DIR/plan.round1.json
#   2. this file as a job array, one task per shard (the --array line above: 4 shards); task i of
#      round R runs
#        dosverify certify MODEL --plan DIR/plan.roundR.json --shard i/N -o DIR/roundR/part_i.json
#      with i = $SLURM_ARRAY_TASK_ID and N = $SLURM_ARRAY_TASK_COUNT;
#   3. the merge job, after the whole array succeeded (afterok on the array's job id):
#        dosverify merge DIR/plan.roundR.json DIR/roundR/part_*.json -o DIR/cert.json \
#                        --next-plan DIR/plan.roundR+1.json
#      exit 0: DIR/cert.json is the certificate (C4's result, C5 and the assembly ran here).
#      exit 3: a C4 pass failed and ω2 shrinks: the merge wrote the next plan, and this job
#              submits round R+1 (steps 2 and 3 again); at most 2 × `passes` rounds in all.
#      other:  the job fails; its output (DIR/merge-roundR-JOBID.out) says why.
#
# Environment: DOSVERIFY (the binary, default `dosverify` on PATH of the compute nodes),
# SHARDS (overrides the array size, e.g. SHARDS=16), PLAN_ARGS (flags for the plan, e.g.
# "--no-extension"; the shards and merges take every setting from the plan). DIR must be on a
# file system the compute nodes share; paths must not contain commas (sbatch --export).
set -euo pipefail

DOSVERIFY=${DOSVERIFY:-dosverify}

# Submit round $3 (the shard array, then the merge) for model $1 in directory $2, after job $4 if
# given. Slurm runs a spooled copy of this file, so its path travels in DOSVERIFY_SBATCH.
submit_round() {
    local model=$1 dir=$2 round=$3 after=${4:-} self=$DOSVERIFY_SBATCH
    local opts=()
    [ -n "$after" ] && opts+=(--dependency=afterok:"$after")
    [ -n "${SHARDS:-}" ] && opts+=(--array=0-$((SHARDS - 1)))
    mkdir -p "$dir/round$round"
    local array
    array=$(sbatch --parsable ${opts[@]+"${opts[@]}"} --chdir="$dir" \
        --export=ALL,DOSVERIFY_STEP=shard,DOSVERIFY_SBATCH="$self",MODEL="$model",DIR="$dir",ROUND="$round" \
        "$self")
    array=${array%%;*}
    local merge
    merge=$(sbatch --parsable --dependency=afterok:"$array" --job-name=dosverify-merge \
        --chdir="$dir" --output="$dir/merge-round$round-%j.out" \
        --export=ALL,DOSVERIFY_SBATCH="$self" \
        --wrap="bash '$self' merge '$model' '$dir' $round")
    echo "round $round: shard array $array, merge job ${merge%%;*}"
}

case "${1:-${DOSVERIFY_STEP:-}}" in
submit)
    [ $# -eq 3 ] || { echo "usage: bash $0 submit MODEL.json DIR" >&2; exit 2; }
    model=$(realpath "$2")
    mkdir -p "$3"
    dir=$(realpath "$3")
    export DOSVERIFY_SBATCH
    DOSVERIFY_SBATCH=$(realpath "$0")
    plan=$(sbatch --parsable --job-name=dosverify-plan --chdir="$dir" \
        --output="$dir/plan-%j.out" \
        --wrap="'$DOSVERIFY' certify '$model' --plan -o '$dir/plan.round1.json' ${PLAN_ARGS:-}")
    echo "plan job ${plan%%;*}"
    submit_round "$model" "$dir" 1 "${plan%%;*}"
    ;;
shard)
    # One array task: shard i of N of round $ROUND, on the CPUs Slurm gave it.
    if [ -n "${SLURM_CPUS_PER_TASK:-}" ]; then
        export RAYON_NUM_THREADS=$SLURM_CPUS_PER_TASK
    fi
    i=$SLURM_ARRAY_TASK_ID
    n=$SLURM_ARRAY_TASK_COUNT
    exec "$DOSVERIFY" certify "$MODEL" --plan "$DIR/plan.round$ROUND.json" --shard "$i/$n" \
        -o "$DIR/round$ROUND/part_$i.json"
    ;;
merge)
    model=$2 dir=$3 round=$4
    rc=0
    "$DOSVERIFY" merge "$dir/plan.round$round.json" "$dir/round$round"/part_*.json \
        -o "$dir/cert.json" --next-plan "$dir/plan.round$((round + 1)).json" || rc=$?
    if [ "$rc" -eq 3 ]; then
        submit_round "$model" "$dir" $((round + 1))
        exit 0
    fi
    exit "$rc"
    ;;
*)
    echo "usage: bash $0 submit MODEL.json DIR   (on the login node; see the comments)" >&2
    exit 2
    ;;
esac
