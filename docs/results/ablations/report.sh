#!/bin/bash
# Reports of the ablations that have finished (run from anywhere): each ablation's safety runs
# beside the reference's plain SAC runs, then summary.md.
set -euo pipefail
cd "$(dirname "$0")/../../.."
OUT=docs/results/ablations
for name in reference frozen random-demos c100 longer-demonstrator expert-demonstrator; do
    exp=results/ablations/$name
    [ -d $exp/hopper/sac+safety ] || continue
    if [ $name != reference ]; then  # the same plain runs for every comparison
        for run in results/ablations/reference/hopper/sac/seed-*; do
            dest=$exp/hopper/sac/$(basename $run)
            mkdir -p $dest
            cp $run/config.json $run/episodes.csv $run/done $dest/
        done
    fi
    .venv/bin/safex report $exp --out $OUT/$name > /dev/null
    rm -f $OUT/$name/*.pdf $OUT/$name/table1.tex
done
.venv/bin/python $OUT/summarise.py
