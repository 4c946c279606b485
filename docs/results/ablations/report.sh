#!/bin/bash
# Publish the ablations that have finished (run from anywhere, in the checkout that ran them):
# the reference (the medium experiment's Hopper runs, in results/medium) and each arm, their
# reports and runs in folders beside this script (`safex report --keep-runs`); regenerate.sh
# (each folder's tables and the many-arm comparison from the committed runs alone; the tests
# run it), then summary.md.
set -euo pipefail
cd "$(dirname "$0")/../../.."
OUT=docs/results/ablations
REF=$OUT/reference/runs/hopper
rm -rf $OUT/reference/runs
.venv/bin/safex report results/medium --out $OUT/reference --keep-runs > /dev/null
{
    echo "# The ablations' tables from their committed runs, from the repository root (written by"
    echo "# report.sh; the tests run every line into a fresh folder and compare the tables)."
    echo "safex report $OUT/reference/runs --out $OUT/reference"
} > $OUT/regenerate.sh.tmp
ARMS="reference=$REF/sac+safety"
for name in frozen random-demos c100 longer-demonstrator expert-demonstrator; do
    exp=results/ablations/$name
    [ -d $exp/hopper/sac+safety ] || continue
    rm -rf $OUT/$name/runs  # the copies are exactly the finished runs of this grid
    .venv/bin/safex report $exp --out $OUT/$name --keep-runs > /dev/null
    echo "safex report $OUT/$name/runs --out $OUT/$name" >> $OUT/regenerate.sh.tmp
    ARMS="$ARMS $name=$OUT/$name/runs/hopper/sac+safety"
done
echo "safex compare plain=$REF/sac $ARMS --out $OUT --scalar safety/rank_corr" \
    >> $OUT/regenerate.sh.tmp
mv $OUT/regenerate.sh.tmp $OUT/regenerate.sh
PATH=.venv/bin:$PATH bash $OUT/regenerate.sh > /dev/null
rm -f $OUT/*.pdf $OUT/*/*.pdf $OUT/*/table1.tex
.venv/bin/python $OUT/summarise.py
.venv/bin/safex page $OUT/README.md  # the page's generated block, from summary.md
