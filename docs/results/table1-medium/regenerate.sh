# The medium-scale Table 1 from its committed runs, from the repository root (written by
# report.sh; the tests run every line into a fresh folder and compare the tables).
safex report docs/results/table1-medium/runs --out docs/results/table1-medium --compare-paper
