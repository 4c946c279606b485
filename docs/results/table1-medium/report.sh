#!/bin/bash
# Publish the finished slices of the medium-scale Table 1 (run from anywhere): each slice's 10
# runs whole into runs/ (config.json, episodes.csv, scalars.csv, done), Hopper's and Walker2d's
# SAC rows from the medium experiment's published runs, then the report of all of them and each
# slice's diagnostics of the safety model (regenerate.sh; the tests run it). A slice with a run
# unfinished is left out, named.
set -euo pipefail
cd "$(dirname "$0")/../../.."
OUT=docs/results/table1-medium
for task in hopper walker2d; do  # the medium experiment's runs are these SAC rows
    for variant in sac sac+safety; do
        mkdir -p $OUT/runs/$task
        rm -rf $OUT/runs/$task/$variant
        cp -r docs/results/medium/runs/$task/$variant $OUT/runs/$task/$variant
    done
done
for exp in results/table1-medium/*/*; do
    [ -d $exp ] || continue
    task=$(basename $(dirname $exp)) variant=$(basename $exp)
    slice=$task:${variant%+safety}
    if ! grep -q "^$slice," $OUT/slices.csv 2>/dev/null; then
        echo "$slice: not finished, not published"
        continue
    fi
    rm -rf $OUT/runs/$task/$variant
    for run in $exp/seed-*; do
        mkdir -p $OUT/runs/$task/$variant/$(basename $run)
        cp $run/config.json $run/episodes.csv $run/scalars.csv $run/done $(ls $run/provenance.json 2>/dev/null) \
            $OUT/runs/$task/$variant/$(basename $run)/
    done
done
{
    echo "# The medium-scale Table 1 from its committed runs, from the repository root (written by"
    echo "# report.sh; the tests run every line into a fresh folder and compare the tables)."
    echo "safex report $OUT/runs --out $OUT --compare-paper"
    # does the model rank the agent's own states? per slice whose runs logged it (the medium
    # experiment's did not: the readings' reference arm repeats them with it)
    for safe in $OUT/runs/*/*+safety; do
        head -1 $safe/seed-0/scalars.csv | grep -q safety/rank_corr || continue
        task=$(basename $(dirname $safe)) algo=$(basename ${safe%+safety})
        echo "safex compare plain=${safe%+safety} +safety=$safe --out $OUT/diagnostics/$task-$algo" \
            "--scalar safety/rank_corr --scalar safety/mean_prediction"
    done
} > $OUT/regenerate.sh
PATH=.venv/bin:$PATH bash $OUT/regenerate.sh > /dev/null
rm -f $OUT/*.pdf $OUT/table1.tex $OUT/diagnostics/*/*.pdf  # the PNGs are what the pages show
