# The medium experiment's tables from its committed runs, from the repository root (the tests
# run every line into a fresh folder and compare the tables).
safex report docs/results/medium/runs --out docs/results/medium --compare-paper
safex page docs/results/medium/README.md
