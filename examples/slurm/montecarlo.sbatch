#!/usr/bin/env bash
# One shard of a Monte Carlo draw, as a task of a Slurm array job: task i of n runs the stops
# whose index is i modulo n (`antiskid montecarlo --shard i+1/n`), on the CPUs Slurm gave it.
#
#   sbatch --array=0-(N-1) examples/slurm/montecarlo.sbatch STOPS SEED OUT [CONFIG]
#
# writes OUT/shard-(i+1)/; examples/slurm/submit.sh submits it with the merge after it.
#SBATCH --job-name=antiskid-mc
#SBATCH --cpus-per-task=1
set -euo pipefail
stops=${1:?usage: montecarlo.sbatch STOPS SEED OUT [CONFIG]}
seed=${2:?}
out=${3:?}
config=${4:-}
: "${SLURM_ARRAY_TASK_ID:?run as an array job (sbatch --array=0-N)}" "${SLURM_ARRAY_TASK_COUNT:?}"
k=$((SLURM_ARRAY_TASK_ID + 1))
exec "${ANTISKID:-antiskid}" montecarlo --stops "$stops" --seed "$seed" \
    --shard "$k/$SLURM_ARRAY_TASK_COUNT" --jobs "${SLURM_CPUS_PER_TASK:-1}" \
    ${config:+--config "$config"} --out "$out/shard-$k" --force
