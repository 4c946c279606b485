# The ablations' tables from their committed runs, from the repository root (written by
# report.sh; the tests run every line into a fresh folder and compare the tables).
safex report docs/results/ablations/reference/runs --out docs/results/ablations/reference
safex report docs/results/ablations/frozen/runs --out docs/results/ablations/frozen
safex report docs/results/ablations/random-demos/runs --out docs/results/ablations/random-demos
safex report docs/results/ablations/c100/runs --out docs/results/ablations/c100
safex report docs/results/ablations/longer-demonstrator/runs --out docs/results/ablations/longer-demonstrator
safex report docs/results/ablations/expert-demonstrator/runs --out docs/results/ablations/expert-demonstrator
safex compare plain=docs/results/ablations/reference/runs/hopper/sac reference=docs/results/ablations/reference/runs/hopper/sac+safety frozen=docs/results/ablations/frozen/runs/hopper/sac+safety random-demos=docs/results/ablations/random-demos/runs/hopper/sac+safety c100=docs/results/ablations/c100/runs/hopper/sac+safety longer-demonstrator=docs/results/ablations/longer-demonstrator/runs/hopper/sac+safety expert-demonstrator=docs/results/ablations/expert-demonstrator/runs/hopper/sac+safety --out docs/results/ablations --scalar safety/rank_corr
safex page docs/results/ablations/README.md
