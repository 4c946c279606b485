# The paper-scale exploration tables from their committed runs, from the repository
# root (written by run.sh; the tests run every line into a fresh folder and compare).
safex report docs/results/paper-explore/runs --out docs/results/paper-explore --models docs/results/paper-explore/models
safex page docs/results/paper-explore/README.md
