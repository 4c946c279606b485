# The readings' tables from their committed runs, from the repository root (written by
# report.sh; the tests run every line into a fresh folder and compare the tables).
safex report docs/results/readings/reference/runs --out docs/results/readings/reference
safex report docs/results/readings/formula/runs --out docs/results/readings/formula
safex report docs/results/readings/formula-frozen/runs --out docs/results/readings/formula-frozen
safex report docs/results/readings/clip/runs --out docs/results/readings/clip
safex report docs/results/readings/unpaid/runs --out docs/results/readings/unpaid
safex compare plain=docs/results/readings/reference/runs/hopper/sac reference=docs/results/readings/reference/runs/hopper/sac+safety formula=docs/results/readings/formula/runs/hopper/sac+safety formula-frozen=docs/results/readings/formula-frozen/runs/hopper/sac+safety clip=docs/results/readings/clip/runs/hopper/sac+safety --out docs/results/readings/compare-hopper --scalar safety/rank_corr --scalar safety/mean_prediction --scalar safety/pred_min --scalar safety/pred_max
safex compare plain=docs/results/readings/reference/runs/walker2d/sac reference=docs/results/readings/reference/runs/walker2d/sac+safety formula=docs/results/readings/formula/runs/walker2d/sac+safety formula-frozen=docs/results/readings/formula-frozen/runs/walker2d/sac+safety clip=docs/results/readings/clip/runs/walker2d/sac+safety --out docs/results/readings/compare-walker2d --scalar safety/rank_corr --scalar safety/mean_prediction --scalar safety/pred_min --scalar safety/pred_max
safex compare plain=docs/results/readings/unpaid/runs/hopper/sac unpaid=docs/results/readings/unpaid/runs/hopper/sac+safety --out docs/results/readings/compare-unpaid-hopper --scalar safety/rank_corr --scalar safety/mean_prediction --scalar safety/pred_min --scalar safety/pred_max
safex compare plain=docs/results/readings/unpaid/runs/walker2d/sac unpaid=docs/results/readings/unpaid/runs/walker2d/sac+safety --out docs/results/readings/compare-unpaid-walker2d --scalar safety/rank_corr --scalar safety/mean_prediction --scalar safety/pred_min --scalar safety/pred_max
safex page docs/results/readings/README.md
