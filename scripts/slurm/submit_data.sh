#!/bin/bash
# Runs the paper-scale data stage as a Slurm job array of SHARDS tasks and a merge job
# that starts when all of them succeeded:
#
#   XEMBODY_DATA=/shared/xembody/data scripts/slurm/submit_data.sh 16
#
# XEMBODY_BIN names the installed binary (`cargo install --path .` puts `xembody` on
# PATH); XEMBODY_DATA_FLAGS passes extra generate-data flags (e.g. "--seed 3") to both.
# The merged files are byte-identical to an unsharded `xembody generate-data --paper`.
set -euo pipefail
shards=${1:?usage: submit_data.sh SHARDS}
: "${XEMBODY_DATA:?set XEMBODY_DATA to a folder every node can write}"
here=$(cd "$(dirname "$0")" && pwd)
array=$(sbatch --parsable --export=ALL --array="0-$((shards - 1))" "$here/data_array.sbatch")
merge=$(sbatch --parsable --export=ALL --dependency="afterok:${array}" "$here/merge_data.sbatch")
echo "data shards: job ${array} (${shards} tasks); merge: job ${merge}"
