"""Table 1 of the paper: Acc Reward, Exp. Length, Task Length per task and row, as printed.

Two things in it do not read as they stand (``docs/paper-readings.md``):

- The paper's text says the enhancement lengthens exploration by 55% for SAC and for Proto and
  by 6% for L2E; its own table, averaged per task, gives SAC +55.4%, Proto +6.0% and L2E +55.1%:
  the text swaps Proto and L2E. :func:`exp_length_gains` computes the table's figures.
- InvertedDoublePendulum's Acc Reward of 9360 is about 9.36 per step over 1000 steps: a
  500-step episode (the cap the paper's own Exp. and Task Lengths of 498-499 imply) cannot reach
  it. See :data:`IDP_NOTE`.
"""

from safex_cli.algorithms import label

PAPER_TABLE1: dict[str, dict[str, tuple[float, float, float]]] = {
    "hopper": {
        "SAC": (3659, 241, 486),
        "SAC+Ours": (3539, 386, 487),
        "Proto": (3322, 415, 415),
        "Proto+Ours": (3428, 450, 447),
        "L2E": (3056, 93, 427),
        "L2E+Ours": (3576, 100, 404),
    },
    "humanoid": {
        "SAC": (826, 24, 38),
        "SAC+Ours": (1387, 49, 68),
        "Proto": (4877, 38, 103),
        "Proto+Ours": (4664, 45, 136),
        "L2E": (129, 8, 7),
        "L2E+Ours": (189, 11, 16),
    },
    "idp": {
        "SAC": (9360, 196, 498),
        "SAC+Ours": (9360, 296, 499),
        "Proto": (9360, 4, 394),
        "Proto+Ours": (9360, 4, 392),
        "L2E": (3882, 2, 21),
        "L2E+Ours": (9360, 3, 161),
    },
    "walker2d": {
        "SAC": (2671, 412, 493),
        "SAC+Ours": (2853, 438, 495),
        "Proto": (2763, 349, 465),
        "Proto+Ours": (3851, 339, 468),
        "L2E": (1236, 67, 410),
        "L2E+Ours": (1374, 151, 391),
    },
}
# The labels of Table 1's rows, per algorithm: (without, with the enhancement).
# the paper's rows of each of its three algorithms, under the registry's labels (one home)
PAPER_ROWS = {algo: (label(algo, False), label(algo, True)) for algo in ("sac", "proto", "l2e")}
# What the paper's text (section 3) says the enhancement does to exploration length, in %.
PAPER_TEXT_GAIN = {"sac": 55.0, "proto": 55.0, "l2e": 6.0}
IDP_NOTE = (
    "The paper's idp Acc Reward (9360 for most rows) is about 9.36 per step over 1000 steps; "
    "safex caps episodes at 500 steps, where the most an episode can earn is about 4680, so "
    "read the idp Acc Reward against half the paper's figure (its Exp. and Task Lengths compare "
    "as they are)."
)


def exp_length_gains() -> dict[str, float]:
    """Per algorithm, the % change in Exp. Length with the enhancement that the paper's Table 1
    gives: the mean over its four tasks of the per-task change (as the text's SAC figure is)."""
    return {
        algo: 100.0
        * sum(t[ours][1] / t[base][1] - 1 for t in PAPER_TABLE1.values())
        / len(PAPER_TABLE1)
        for algo, (base, ours) in PAPER_ROWS.items()
    }
