#!/bin/bash
# The readings the paper leaves open, at the medium scale on Hopper and Walker2d, each arm paired
# with the medium experiment's runs by common random numbers, from the repository root:
#   bash docs/results/readings/run.sh     (about 2.3 hours on 2 cores; rerunning resumes)
# then report.sh publishes them. Run it on the machine that ran the medium experiment: the
# pairing is exact only where one CPU computed every run.
set -euo pipefail
cd "$(dirname "$0")/../../.."
S=".venv/bin/safex"
G=docs/results/readings/grids
D=data/demos
# the reference: the medium experiment's plain runs as published; its Hopper +safety runs as
# the ablations reran them with the diagnostics (their episodes equal the medium's); Walker2d's
# +safety runs again
for run in docs/results/medium/runs/*/sac/seed-* docs/results/ablations/reference/runs/hopper/sac+safety/seed-*; do
    dest=results/readings/reference/${run#docs/results/*/runs/}
    [ -f $dest/done ] || { mkdir -p $dest && cp $run/* $dest/; }
done
$S grid --config $G/reference.toml --workers 2  # also records data/demos/medium if missing
mkdir -p $D/readings-formula
for task in hopper walker2d; do  # the medium's demonstrations, their final states relabelled
    if [ ! -f $D/readings-formula/$task.h5 ]; then
        cp $D/medium/$task.h5 $D/readings-formula/tmp.h5
        $S label $D/readings-formula/tmp.h5 --terminal-label formula
        mv $D/readings-formula/tmp.h5 $D/readings-formula/$task.h5
    fi
done
for grid in formula formula-frozen clip unpaid; do
    $S grid --config $G/$grid.toml --workers 2
done
