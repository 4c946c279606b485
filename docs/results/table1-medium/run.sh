#!/bin/bash
# The paper's Table 1 at the medium scale, a slice at a time, from the repository root:
#   bash docs/results/table1-medium/run.sh [TASK:ALGO ...]
# A slice is one task and one algorithm with and without the safety model, 10 runs, small
# enough for one sitting; without arguments every slice not yet published runs, in order.
# Rerunning resumes a slice's runs; report.sh publishes each finished slice whole, and a slice
# is recorded in slices.csv (CPU, start and end, wall minutes, the commit it started on) once
# all its runs are done.
# Hopper's and Walker2d's SAC slices are the medium experiment's runs (report.sh copies them).
set -euo pipefail
cd "$(dirname "$0")/../../.."
HERE=docs/results/table1-medium
SLICES=("$@")
if [ ${#SLICES[@]} -eq 0 ]; then
    SLICES=(humanoid:sac idp:sac)
    for algo in proto l2e; do
        for task in hopper walker2d humanoid idp; do SLICES+=("$task:$algo"); done
    done
fi
[ -f $HERE/slices.csv ] || echo "slice,cpu,start,end,wall_min,commit" > $HERE/slices.csv
for slice in "${SLICES[@]}"; do
    task=${slice%%:*} algo=${slice##*:}
    if grep -q "^$slice," $HERE/slices.csv; then
        echo "$slice: published already"
        continue
    fi
    start=$(date -u +%FT%TZ); t0=$(date +%s)
    # the code the slice runs: HEAD when it starts, marked if safex_cli differs from it
    commit=$(git rev-parse --short HEAD)
    git diff --quiet HEAD -- safex_cli || commit="$commit+dirty"
    .venv/bin/safex grid --config $HERE/grid.toml --tasks $task --algos $algo --workers 2
    done_runs=$(find results/table1-medium/$task/$algo results/table1-medium/$task/$algo+safety \
        -name done 2>/dev/null | wc -l)
    if [ "$done_runs" -eq 10 ]; then
        cpu=$(lscpu | sed -n 's/^Model name: *//p' | head -1)
        echo "$slice,\"$cpu\",$start,$(date -u +%FT%TZ),$(( ($(date +%s) - t0) / 60 )),$commit" >> $HERE/slices.csv
    fi
done
