"""Policies as functions of the full state, the one rollout path they all share (policy.py), networks
exported from other libraries (mlp.py), and the control engineer's identification baseline (sysid.py).
"""
