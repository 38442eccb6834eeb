"""`segctl train-sae`: Algorithm 2 on collected data, validated on other collected data.

The run itself is segctl/jobs/train_sae.py, which the sweep's workers share.
"""

from segctl.jobs.train_sae import prepare

__all__ = ["prepare"]
