#!/bin/bash
# One shard of the paper-scale evaluation stage per array task: every method's part of
# the trials in the simulator, into $XEMBODY_RUN/evaluation/shard-I-of-N/.
# Submitted by scripts/slurm/submit_evaluate.sh; see README.md, "Sharded runs on a cluster".
#SBATCH --job-name=xembody-evaluate
#SBATCH --cpus-per-task=8
#SBATCH --mem=16G
#SBATCH --time=02:00:00
#SBATCH --output=%x-%A_%a.out
set -euo pipefail
: "${XEMBODY_RUN:?set XEMBODY_RUN to the shared run folder}"
: "${XEMBODY_BIN:=xembody}"
# The stages before the evaluation exist (the prepare job made them), so they are reused.
"$XEMBODY_BIN" pipeline --paper ${XEMBODY_RUN_FLAGS:-} --out "$XEMBODY_RUN" \
    --shard "${SLURM_ARRAY_TASK_ID}/${SLURM_ARRAY_TASK_COUNT}"
