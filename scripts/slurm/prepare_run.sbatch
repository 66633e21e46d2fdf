#!/bin/bash
# The stages before the evaluation (data, training, latent alignment) of a paper-scale
# run, reused where their outputs exist (e.g. data merged by submit_data.sh).
# Submitted by scripts/slurm/submit_evaluate.sh.
#SBATCH --job-name=xembody-prepare
#SBATCH --cpus-per-task=16
#SBATCH --mem=32G
#SBATCH --time=06:00:00
#SBATCH --output=%x-%j.out
set -euo pipefail
: "${XEMBODY_RUN:?set XEMBODY_RUN to the shared run folder}"
: "${XEMBODY_BIN:=xembody}"
"$XEMBODY_BIN" pipeline --paper ${XEMBODY_RUN_FLAGS:-} --out "$XEMBODY_RUN" --prepare
