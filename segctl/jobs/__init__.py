"""The runs more than one command launches: a train-ac run and a train-sae run, each as a Plan.

`segctl train-ac` and `train-sae` run one; `train-ac --seeds` runs one per seed; a sweep's
workers run one per configuration and seed. Each module's `prepare(context, ...) -> Plan`
loads and checks every input (nothing written) and `segctl.runner.execute` runs the plan.
"""
