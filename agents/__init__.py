"""Learned agents: hyperparameters, residual wrapper, shipped agents."""
