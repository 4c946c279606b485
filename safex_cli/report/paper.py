"""Table 1 of the paper (``paper.txt``): Acc Reward, Exp. Length, Task Length per task and row."""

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
# The paper's reported change in exploration length from the enhancement (section 3).
PAPER_EXP_LENGTH_GAIN = {"sac": 55.0, "proto": 55.0, "l2e": 6.0}
