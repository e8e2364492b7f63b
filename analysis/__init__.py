"""Analysis tools over trained agents and runs, each a command (``python -m analysis.NAME --help``):

- ``front_curve``: every checkpoint of runs against the paper controller's front;
- ``hard_shifts``: the shifts that stay above the comfort bound for every controller setting;
- ``plan_effect``: how much of a plan agent's result its plans make.

They read the library (``ddct_gym``, ``baselines``, ``agents``); nothing in it imports them.
"""
