# The medium-scale Table 1 from its committed runs, from the repository root (written by
# report.sh; the tests run every line into a fresh folder and compare the tables).
safex report docs/results/table1-medium/runs --out docs/results/table1-medium --compare-paper
safex compare plain=docs/results/table1-medium/runs/hopper/l2e +safety=docs/results/table1-medium/runs/hopper/l2e+safety --out docs/results/table1-medium/diagnostics/hopper-l2e --scalar safety/rank_corr --scalar safety/mean_prediction
safex compare plain=docs/results/table1-medium/runs/hopper/proto +safety=docs/results/table1-medium/runs/hopper/proto+safety --out docs/results/table1-medium/diagnostics/hopper-proto --scalar safety/rank_corr --scalar safety/mean_prediction
safex compare plain=docs/results/table1-medium/runs/humanoid/l2e +safety=docs/results/table1-medium/runs/humanoid/l2e+safety --out docs/results/table1-medium/diagnostics/humanoid-l2e --scalar safety/rank_corr --scalar safety/mean_prediction
safex compare plain=docs/results/table1-medium/runs/humanoid/proto +safety=docs/results/table1-medium/runs/humanoid/proto+safety --out docs/results/table1-medium/diagnostics/humanoid-proto --scalar safety/rank_corr --scalar safety/mean_prediction
safex compare plain=docs/results/table1-medium/runs/humanoid/sac +safety=docs/results/table1-medium/runs/humanoid/sac+safety --out docs/results/table1-medium/diagnostics/humanoid-sac --scalar safety/rank_corr --scalar safety/mean_prediction
safex compare plain=docs/results/table1-medium/runs/idp/l2e +safety=docs/results/table1-medium/runs/idp/l2e+safety --out docs/results/table1-medium/diagnostics/idp-l2e --scalar safety/rank_corr --scalar safety/mean_prediction
safex compare plain=docs/results/table1-medium/runs/idp/proto +safety=docs/results/table1-medium/runs/idp/proto+safety --out docs/results/table1-medium/diagnostics/idp-proto --scalar safety/rank_corr --scalar safety/mean_prediction
safex compare plain=docs/results/table1-medium/runs/idp/sac +safety=docs/results/table1-medium/runs/idp/sac+safety --out docs/results/table1-medium/diagnostics/idp-sac --scalar safety/rank_corr --scalar safety/mean_prediction
safex compare plain=docs/results/table1-medium/runs/walker2d/l2e +safety=docs/results/table1-medium/runs/walker2d/l2e+safety --out docs/results/table1-medium/diagnostics/walker2d-l2e --scalar safety/rank_corr --scalar safety/mean_prediction
safex compare plain=docs/results/table1-medium/runs/walker2d/proto +safety=docs/results/table1-medium/runs/walker2d/proto+safety --out docs/results/table1-medium/diagnostics/walker2d-proto --scalar safety/rank_corr --scalar safety/mean_prediction
safex compare plain=docs/results/table1-medium/runs/walker2d/sac +safety=docs/results/table1-medium/runs/walker2d/sac+safety --out docs/results/table1-medium/diagnostics/walker2d-sac --scalar safety/rank_corr --scalar safety/mean_prediction
safex page docs/results/table1-medium/README.md
