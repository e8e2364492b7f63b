"""Integrations with other frameworks: Ray Tune sweeps of training runs (``ray_tune``) and RLlib
PPO on the native vector env (``rllib``)."""
