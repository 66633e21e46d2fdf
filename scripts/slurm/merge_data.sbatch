#!/bin/bash
# Combines the data shards into the four MCAP files an unsharded run writes.
# Submitted by scripts/slurm/submit_data.sh after every shard succeeded.
#SBATCH --job-name=xembody-merge
#SBATCH --cpus-per-task=2
#SBATCH --mem=8G
#SBATCH --time=00:20:00
#SBATCH --output=%x-%j.out
set -euo pipefail
: "${XEMBODY_DATA:?set XEMBODY_DATA to the shared data folder}"
: "${XEMBODY_BIN:=xembody}"
"$XEMBODY_BIN" generate-data --paper ${XEMBODY_DATA_FLAGS:-} --out "$XEMBODY_DATA" --merge
