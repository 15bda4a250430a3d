#!/bin/bash
# Submits a whole experiment grid as one SLURM job array, one task per cell.
#
#   deploy/slurm/submit-grid.sh deploy/experiments/paper.toml /shared/runs/paper \
#       --ntasks-per-node=24 --time=04:00:00 --array-limit=8
#
# Extra flags go to sbatch (--array-limit=K caps the tasks running at once).
# Submitting again is safe: finished cells are skipped, others resume.
set -euo pipefail
file=${1:?usage: submit-grid.sh FILE OUT [sbatch flags]}
out=${2:?usage: submit-grid.sh FILE OUT [sbatch flags]}
shift 2
here=$(cd "$(dirname "$0")" && pwd)
bin=${PULVINUS_BIN:-$PWD/target/release}
cells=$("$bin/master" experiment "$file" --out "$out" --dry-run 2>/dev/null | wc -l)
[[ "$cells" -gt 0 ]] || { echo "submit-grid: $file has no cells" >&2; exit 2; }
limit=""
args=()
for a in "$@"; do
    case "$a" in
    --array-limit=*) limit="%${a#--array-limit=}" ;;
    *) args+=("$a") ;;
    esac
done
PULVINUS_BIN=$bin exec sbatch --export=ALL --array="0-$((cells - 1))$limit" "${args[@]}" \
    "$here/pulvinus.sbatch" grid "$file" "$out"
