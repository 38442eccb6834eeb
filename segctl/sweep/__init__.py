"""The sweep's Optuna machinery: where the study lives (storage), what is tried next (sampler),
the processes that run configurations (workers), the sweep's watch over them (supervision), and
the results read back from the study alone (results). `segctl sweep` (commands/sweep.py) puts
them together.
"""
