#!/bin/bash
# The paper's exploration phase at its own scale, one round at a time, from the repository root:
#   [CELLS=algo/task,...] bash docs/results/paper-explore/run.sh [COMMIT]
# Runs the grid of grid.toml (its cells in their declared order, this round's seeds of each
# undecided cell) from a git worktree pinned at COMMIT (default: the commit in `commit`, written
# at the first round), so that no later change of the code can change a run in flight; a round
# moves to a newer commit only between rounds, by naming it. Start it in the background
# (setsid nohup ... &) at a sitting's start; stop it with Ctrl-C (or SIGINT to its group).
# With CELLS, only those cells' runs of this round start (sitting.py: the runs a sitting's hours
# let finish), on the committed models; without CELLS, on a machine that lacks the committed
# demonstrations, it refuses (the grid would record and pretrain new ones). With PUBLISH_ONLY=1 nothing runs: it restores, then
# publishes what the worktree holds (for a round whose own publishing failed).
#
# A machine may keep nothing but the repository between sittings (a run stopped at a
# checkpoint resumes only where the scratch space survives: its replay buffer alone is 1.3 to
# 1.8 GB, too large to commit), so what makes a cell's inference whole is committed as it is
# made: the pretrained models once, and the demonstrations' digests (the files, 2 to 24 MB,
# stay outside git; one demonstrator and one model per task, every round), each finished
# run's small files (runs/), and the rule.
# Every call first restores them into the worktree, then runs, then publishes what finished.
set -uo pipefail
# One function, read whole before any of it runs: bash reads a script as it goes, so a commit
# that edits this file during a round would otherwise change what the round does next.
main() {
cd "$(dirname "$0")/../../.."
ROOT=$PWD
HERE=$ROOT/docs/results/paper-explore
COMMIT=${1:-$(cat $HERE/commit 2>/dev/null || git rev-parse --short HEAD)}
PIN=/tmp/safex-paper-explore-$COMMIT
[ -d $PIN ] || git worktree add -f --detach $PIN $COMMIT || exit 2
[ -e $PIN/.venv ] || ln -s $ROOT/.venv $PIN/.venv
[ -f $HERE/commit ] || echo $COMMIT > $HERE/commit
export PYTHONPATH=$PIN  # the pinned safex, whatever the virtual environment's own points at
cd $PIN
# restore: demonstrations, models and finished runs as committed
mkdir -p docs/results/paper-explore/demos results/paper-explore data/models
cp -n $HERE/demos/*.h5 docs/results/paper-explore/demos/ 2>/dev/null
if [ -f $HERE/demos/SHA256SUMS ] && [ -z "${CELLS:-}${PUBLISH_ONLY:-}" ] &&
    ! (cd docs/results/paper-explore/demos && sha256sum --status -c $HERE/demos/SHA256SUMS 2>/dev/null); then
    # the demonstrations are not in git: without them the pinned grid would record and pretrain
    # again, and the round would use models other than the committed models/
    echo "error: the demonstrations here are not the ones demos/SHA256SUMS names (or are" \
        "missing), so this round would make new models: run it on the committed ones with" \
        "CELLS=<the undecided cells> bash docs/results/paper-explore/run.sh." >&2
    exit 2
fi
for model in $HERE/models/*/; do  # pretrain's own folder for them: data/models/<task>/
    [ -d $model ] && cp -rn $model data/models/
done
[ -d $HERE/runs ] && cp -rn $HERE/runs/. results/paper-explore/
STARTED=$(date -u +%FT%TZ)
echo "round from $STARTED on $(lscpu | sed -n 's/^Model name: *//p' | head -1), commit $COMMIT"
# the pinned code's provenance.json names no machine and records no stop: this round's are
# recorded beside the runs (rounds.csv, by the repository's own safex; report.md reads it)
ROUNDS="env PYTHONPATH=$ROOT .venv/bin/python -P -m safex_cli.rounds"  # -P: not the pin's, in the cwd
$ROUNDS count results/paper-explore > results/.round-before.json
if [ -n "${PUBLISH_ONLY:-}" ]; then  # publish what finished, run nothing (after a failed publish)
    echo "PUBLISH_ONLY: no run starts"
elif [ -n "${CELLS:-}" ]; then  # a sitting that starts only the cells its hours allow (sitting.py)
    .venv/bin/python $HERE/sitting.py --config $HERE/grid.toml --cells "$CELLS" --workers 2
else
    .venv/bin/safex grid --config $HERE/grid.toml --workers 2
fi
echo "grid ended with status $? at $(date -u +%FT%TZ)"
[ -n "${PUBLISH_ONLY:-}" ] || $ROUNDS record results/paper-explore --before results/.round-before.json \
    --started $STARTED --commit $COMMIT --out results/paper-explore/rounds.csv
# publish: the demonstrations and models made here (once), every finished run, the report
mkdir -p $HERE/demos $HERE/models
cp -n docs/results/paper-explore/demos/*.h5 $HERE/demos/ 2>/dev/null
[ -f $HERE/demos/SHA256SUMS ] || (cd $HERE/demos && sha256sum *.h5 > SHA256SUMS)
for model in data/models/*/; do
    [ -f $model/safety.pt ] && cp -rn $model $HERE/models/
done
rm -f $HERE/models/*/*.pdf
# the report by the repository's own safex, not the pin's: the runs are the pinned code's, what
# publishes them is today's (it refuses, in one sentence, a folder with no finished run yet);
# then once more from the committed copies, as regenerate.sh does, so that the published
# report names the folder it reads
if PYTHONPATH=$ROOT .venv/bin/safex report results/paper-explore --out $HERE --keep-runs > /dev/null &&
    (cd $ROOT && PYTHONPATH=$ROOT .venv/bin/safex report docs/results/paper-explore/runs \
        --out docs/results/paper-explore --models docs/results/paper-explore/models > /dev/null); then
    {
        echo "# The paper-scale exploration tables from their committed runs, from the repository"
        echo "# root (written by run.sh; the tests run every line into a fresh folder and compare)."
        echo "safex report docs/results/paper-explore/runs --out docs/results/paper-explore" \
            "--models docs/results/paper-explore/models"
        echo "safex page docs/results/paper-explore/README.md"
    } > $HERE/regenerate.sh
    (cd $ROOT && PYTHONPATH=$ROOT .venv/bin/safex page docs/results/paper-explore/README.md > /dev/null)
fi
}
main "$@"; exit  # one line: bash has parsed the exit before main runs, whatever an edit moves
