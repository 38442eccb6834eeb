"""'ac': the standard actor-critic, Algorithm 1 (Algorithm 3 with an encoder); nothing between trials."""

from segctl.rl.learners import Learner, register

LEARNER = register(Learner(
    name="ac",
    description="Algorithm 1: TD(lambda) critic, actor from exploration (Eq. 2.1.16)",
    colour="tab:blue",
))
