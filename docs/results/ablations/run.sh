#!/bin/bash
# The Hopper ablations at the medium scale, every arm paired with the medium experiment's plain
# Hopper runs by common random numbers, one grid after another, from the repository root:
#   bash docs/results/ablations/run.sh     (about 1 hour on 2 cores after the medium experiment,
#                                           1.5 hours without it; rerunning resumes)
# then report.sh publishes them. Run every grid on the machine that ran the medium experiment:
# seed by seed the arms share their random numbers with its runs, and the pairing is exact only
# where one CPU computed them all.
set -euo pipefail
cd "$(dirname "$0")/../../.."
S=".venv/bin/safex"
G=docs/results/ablations/grids
D=data/demos
$S grid --config $G/reference.toml --workers 2  # the medium experiment's Hopper half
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
