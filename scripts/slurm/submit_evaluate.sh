#!/bin/bash
# Runs the paper-scale evaluation stage as a Slurm job array of SHARDS tasks: a prepare
# job (data, training, latent alignment; reused where they exist), then the array, then
# a merge job that starts when every shard succeeded and finishes the run (report.md):
#
#   XEMBODY_RUN=/shared/xembody/run scripts/slurm/submit_evaluate.sh 32
#
# To shard the data stage too, first run submit_data.sh with
# XEMBODY_DATA=$XEMBODY_RUN/data and submit this after its merge job (sbatch's
# --dependency, or wait). XEMBODY_BIN names the installed binary; XEMBODY_RUN_FLAGS
# passes extra pipeline flags (e.g. "--seed 3") to every job.
# The merge job writes evaluation/trials.csv (byte-identical to an unsharded run's),
# results.csv, the figures and report.md, as an unsharded run would.
set -euo pipefail
shards=${1:?usage: submit_evaluate.sh SHARDS}
: "${XEMBODY_RUN:?set XEMBODY_RUN to a folder every node can write}"
here=$(cd "$(dirname "$0")" && pwd)
prepare=$(sbatch --parsable --export=ALL "$here/prepare_run.sbatch")
array=$(sbatch --parsable --export=ALL --dependency="afterok:${prepare}" \
    --array="0-$((shards - 1))" "$here/evaluate_array.sbatch")
merge=$(sbatch --parsable --export=ALL --dependency="afterok:${array}" "$here/merge_evaluate.sbatch")
echo "prepare: job ${prepare}; evaluation shards: job ${array} (${shards} tasks); merge: job ${merge}"
