#!/usr/bin/env bash
# Submit a Monte Carlo draw to Slurm: SHARDS array tasks, then the merge once all have ended
# well. Prints the two job IDs. ANTISKID names the executable (default: antiskid on PATH);
# extra sbatch options (partition, account, CPUs per task) go in SBATCH_OPTS.
#
#   examples/slurm/submit.sh STOPS SEED SHARDS OUT [CONFIG]
#   squeue; cat OUT/merged/report.md
set -euo pipefail
stops=${1:?usage: submit.sh STOPS SEED SHARDS OUT [CONFIG]}
seed=${2:?}
shards=${3:?}
out=${4:?}
config=${5:-}
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out"
out=$(cd "$out" && pwd)
[ -z "$config" ] || config=$(cd "$(dirname "$config")" && pwd)/$(basename "$config")
# shellcheck disable=SC2086
array=$(sbatch --parsable ${SBATCH_OPTS:-} --array="0-$((shards - 1))" -o "$out/slurm-%A_%a.txt" \
    "$here/montecarlo.sbatch" "$stops" "$seed" "$out" $config)
# shellcheck disable=SC2086
merge=$(sbatch --parsable ${SBATCH_OPTS:-} --dependency="afterok:$array" -o "$out/slurm-merge-%j.txt" \
    "$here/merge.sbatch" "$out")
echo "array job $array ($shards shards), merge job $merge: $out/merged/report.md when it has run"
