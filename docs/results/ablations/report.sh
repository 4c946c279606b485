#!/bin/bash
# Publish the ablations that have finished (run from anywhere): each arm's report and runs in its
# folder beside this script (`safex report --keep-runs`), regenerate.sh (each arm's tables and the
# many-arm comparison against the medium experiment's published Hopper runs, from committed runs
# alone; the tests run it), then summary.md.
set -euo pipefail
cd "$(dirname "$0")/../../.."
OUT=docs/results/ablations
MEDIUM=docs/results/medium/runs/hopper
ARMS="reference=$MEDIUM/sac+safety"
{
    echo "# The ablations' tables from their committed runs, from the repository root (written by"
    echo "# report.sh; the tests run every line into a fresh folder and compare the tables)."
} > $OUT/regenerate.sh.tmp
for name in frozen random-demos c100 longer-demonstrator expert-demonstrator; do
    exp=results/ablations/$name
    [ -d $exp/hopper/sac+safety ] || continue
    rm -rf $OUT/$name/runs  # the copies are exactly the finished runs of this grid
    .venv/bin/safex report $exp --out $OUT/$name --keep-runs > /dev/null
    echo "safex report $OUT/$name/runs --out $OUT/$name" >> $OUT/regenerate.sh.tmp
    ARMS="$ARMS $name=$OUT/$name/runs/hopper/sac+safety"
done
echo "safex compare plain=$MEDIUM/sac $ARMS --out $OUT" >> $OUT/regenerate.sh.tmp
mv $OUT/regenerate.sh.tmp $OUT/regenerate.sh
PATH=.venv/bin:$PATH bash $OUT/regenerate.sh > /dev/null
rm -f $OUT/*/*.pdf $OUT/*/table1.tex
.venv/bin/python $OUT/summarise.py
