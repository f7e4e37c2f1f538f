#!/usr/bin/env bash
# Join the shards of a Monte Carlo draw (run after the array job: --dependency=afterok:JOBID):
# OUT/merged/ holds the files an unsharded run of the same draw writes, byte for byte.
#
#   sbatch --dependency=afterok:JOBID examples/slurm/merge.sbatch OUT
#SBATCH --job-name=antiskid-mc-merge
#SBATCH --cpus-per-task=1
set -euo pipefail
out=${1:?usage: merge.sbatch OUT}
exec "${ANTISKID:-antiskid}" montecarlo merge --out "$out/merged" --force "$out"/shard-*
