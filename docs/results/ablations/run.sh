#!/bin/bash
# The Hopper ablations at the medium scale, every arm paired with the reference's plain SAC runs
# by common random numbers, one grid after another, from the repository root:
#   bash docs/results/ablations/run.sh        (about 2.5 hours on 2 cores; rerunning resumes)
# then `bash docs/results/ablations/report.sh` publishes them. Run every grid on one machine:
# seed by seed the arms share their random numbers with the reference, and the pairing is exact
# only where one CPU computed them all.
set -euo pipefail
cd "$(dirname "$0")/../../.."
S=".venv/bin/safex"
G=docs/results/ablations/grids
D=data/demos
$S grid --config $G/reference.toml --workers 2  # records data/demos/medium as reproduce does
$S grid --config $G/frozen.toml --workers 2
mkdir -p $D/ablation-random-demos $D/ablation-c100 $D/ablation-longer-demonstrator \
    $D/ablation-expert-demonstrator
if [ ! -f $D/ablation-c100/hopper.h5 ]; then  # the reference's demonstrations, labelled with C = 100
    cp $D/medium/hopper.h5 $D/ablation-c100/tmp.h5
    $S label $D/ablation-c100/tmp.h5 --c 100
    mv $D/ablation-c100/tmp.h5 $D/ablation-c100/hopper.h5
fi
$S grid --config $G/c100.toml --workers 2
[ -f $D/ablation-longer-demonstrator/hopper.h5 ] ||
    $S record-demos hopper --policy sac --demonstrator-steps 20000 --episodes 100 \
        --out $D/ablation-longer-demonstrator/hopper.h5
$S grid --config $G/longer-demonstrator.toml --workers 2
[ -f $D/ablation-random-demos/hopper.h5 ] ||
    $S record-demos hopper --policy random --episodes 100 --out $D/ablation-random-demos/hopper.h5
$S grid --config $G/random-demos.toml --workers 2
# An expert: the same SAC demonstrator trained 20 times longer than the reference's (5000 steps)
[ -f $D/ablation-expert-demonstrator/hopper.h5 ] ||
    $S record-demos hopper --policy sac --demonstrator-steps 100000 --episodes 100 \
        --out $D/ablation-expert-demonstrator/hopper.h5
$S grid --config $G/expert-demonstrator.toml --workers 2
bash docs/results/ablations/report.sh
