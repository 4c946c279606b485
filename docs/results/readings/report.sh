#!/bin/bash
# Publish the readings that have finished (run from anywhere): each arm's report and runs in its
# folder beside this script (`safex report --keep-runs`), then regenerate.sh (each arm's tables,
# per task the arms against the medium experiment's plain runs, and the run without the alive
# bonus against its own plain runs; the tests run it).
set -euo pipefail
cd "$(dirname "$0")/../../.."
OUT=docs/results/readings
REF=docs/results/readings/reference/runs
{
    echo "# The readings' tables from their committed runs, from the repository root (written by"
    echo "# report.sh; the tests run every line into a fresh folder and compare the tables)."
} > $OUT/regenerate.sh.tmp
for name in reference formula formula-frozen clip unpaid; do
    exp=results/readings/$name
    [ -d $exp ] || continue
    want=10; case $name in reference|unpaid) want=20;; esac  # its runs: an arm is published whole
    if [ "$(find $exp -name done | wc -l)" -lt $want ]; then
        echo "$name: not finished, not published"
        continue
    fi
    rm -rf $OUT/$name/runs
    .venv/bin/safex report $exp --out $OUT/$name --keep-runs > /dev/null
done
for name in reference formula formula-frozen clip unpaid; do  # every arm published, now or before
    if [ -d $OUT/$name/runs ]; then
        echo "safex report $OUT/$name/runs --out $OUT/$name" >> $OUT/regenerate.sh.tmp
    fi
done
for task in hopper walker2d; do  # the readings of one environment against its plain runs
    ARMS="reference=$REF/$task/sac+safety"
    for name in formula formula-frozen clip; do
        [ -d $OUT/$name/runs/$task/sac+safety ] && ARMS="$ARMS $name=$OUT/$name/runs/$task/sac+safety"
    done
    echo "safex compare plain=$REF/$task/sac $ARMS --out $OUT/compare-$task" \
        "--scalar safety/rank_corr --scalar safety/mean_prediction" \
        "--scalar safety/pred_min --scalar safety/pred_max" >> $OUT/regenerate.sh.tmp
done
for task in hopper walker2d; do  # without the alive bonus: against its own plain runs
    [ -d $OUT/unpaid/runs/$task/sac+safety ] || continue
    echo "safex compare plain=$OUT/unpaid/runs/$task/sac" \
        "unpaid=$OUT/unpaid/runs/$task/sac+safety --out $OUT/compare-unpaid-$task" \
        "--scalar safety/rank_corr --scalar safety/mean_prediction" \
        "--scalar safety/pred_min --scalar safety/pred_max" >> $OUT/regenerate.sh.tmp
done
mv $OUT/regenerate.sh.tmp $OUT/regenerate.sh
PATH=.venv/bin:$PATH bash $OUT/regenerate.sh > /dev/null
rm -f $OUT/*/*.pdf $OUT/*/table1.tex
