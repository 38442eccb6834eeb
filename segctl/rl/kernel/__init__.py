"""The compiled per-step code every learner shares: the trial kernel (actor_critic.py), Algorithm 1's
updates one function per equation (updates.py), the RBF features, the records the kernels take, the
actor's step (learning_step.py: Eq. 2.1.16 or MLAC's), MLAC's process model, mbac's learned model and
its lookahead actor, and the replay buffer. numba compiles the trial as one function, so a learner's
per-step update lives here, chosen by the step kind (records.STEP_KINDS); nothing here reads the
learner table.
"""
