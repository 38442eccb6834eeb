"""'er-ac': Algorithm 1 with experience replay (Adam, Busoniu and Babuska 2012; rl/kernel/replay.py)."""

from segctl.rl.learners import Learner, register

LEARNER = register(Learner(
    name="er-ac",
    description="Algorithm 1 plus experience replay after each trial ([replay], Adam et al. 2012)",
    colour="tab:orange",
    replay="required",
))
