"""Baseline shift controllers (the paper controller and an open-loop ramp)."""
