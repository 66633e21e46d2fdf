#!/bin/bash
# One shard of the paper-scale data stage per array task.
# Submitted by scripts/slurm/submit_data.sh; see README.md, "Sharded runs on a cluster".
#SBATCH --job-name=xembody-data
#SBATCH --cpus-per-task=8
#SBATCH --mem=8G
#SBATCH --time=01:00:00
#SBATCH --output=%x-%A_%a.out
set -euo pipefail
: "${XEMBODY_DATA:?set XEMBODY_DATA to the shared data folder}"
: "${XEMBODY_BIN:=xembody}"
# Slurm numbers array tasks from --array's first index (0 here) and reports the count.
"$XEMBODY_BIN" generate-data --paper ${XEMBODY_DATA_FLAGS:-} \
    --out "$XEMBODY_DATA" \
    --shard "${SLURM_ARRAY_TASK_ID}/${SLURM_ARRAY_TASK_COUNT}"
