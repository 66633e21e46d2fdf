#!/bin/bash
# Finishes the run: combines the evaluation shards into $XEMBODY_RUN/evaluation/trials.csv
# (byte-identical to an unsharded run's), then reuses the stages before the evaluation and
# writes results.csv, the figures and report.md as an unsharded run does (wall-clock
# figures aside: T_gen, the planner's time per update, stage times, the date). Needs the
# shards' flags (the same XEMBODY_RUN_FLAGS). Submitted by scripts/slurm/submit_evaluate.sh
# after every shard succeeded.
#SBATCH --job-name=xembody-merge-evaluate
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=00:30:00
#SBATCH --output=%x-%j.out
set -euo pipefail
: "${XEMBODY_RUN:?set XEMBODY_RUN to the shared run folder}"
: "${XEMBODY_BIN:=xembody}"
"$XEMBODY_BIN" pipeline --paper ${XEMBODY_RUN_FLAGS:-} --out "$XEMBODY_RUN" --merge
