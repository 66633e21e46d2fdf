#!/bin/bash
# Combines the evaluation shards into $XEMBODY_RUN/evaluation/trials.csv, byte-identical
# to an unsharded run's. Submitted by scripts/slurm/submit_evaluate.sh after every shard
# succeeded.
#SBATCH --job-name=xembody-merge-evaluate
#SBATCH --cpus-per-task=1
#SBATCH --mem=2G
#SBATCH --time=00:10:00
#SBATCH --output=%x-%j.out
set -euo pipefail
: "${XEMBODY_RUN:?set XEMBODY_RUN to the shared run folder}"
: "${XEMBODY_BIN:=xembody}"
"$XEMBODY_BIN" pipeline --paper ${XEMBODY_RUN_FLAGS:-} --out "$XEMBODY_RUN" --merge
