"""The paper's published numbers, for side-by-side comparison (Chen et al. 2019, Table I).

Success rates in the dense roundabout, 50 trials each, in % of episodes reaching each
checkpoint.
"""

PAPER_TABLE = {
    "DDQN": {"entrance": 80, "first_exit": 52, "second_exit": 38, "desired_exit": 8, "goal": 0},
    "TD3": {"entrance": 88, "first_exit": 74, "second_exit": 2, "desired_exit": 0, "goal": 0},
    "SAC": {"entrance": 86, "first_exit": 80, "second_exit": 74, "desired_exit": 64, "goal": 58},
}
