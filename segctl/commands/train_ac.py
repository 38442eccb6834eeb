"""`segctl train-ac`: Algorithm 1 (Algorithm 3 with an encoder), with checkpoints and resume.

The run itself is segctl/jobs/train_ac.py, which `train-ac --seeds` and the sweep's workers share.
"""

from segctl.jobs.train_ac import prepare

__all__ = ["prepare"]
