"""The agent kinds: what a policy acts through. train.py trains them and agents/loading.py loads them.

- ``direct``: the env's own action (in the action mode its run trains in); one step is 10 ms.
- ``residual``: a bounded correction of the paper controller's action (``agents/residual.py``);
  10 ms.
- ``plan``: the controller's plan for the shift, chosen at its first step (``agents/plan.py``);
  one step is one whole shift.
- ``plan+residual``: the plan at a shift's first step and a correction at every step
  (``agents/plan_residual.py``); 10 ms.

How a kind is trained is a preset (``agents/hyperparams/<algo>_<preset>.yml``, ``--preset``);
each kind has its default one (``AgentKind.preset``): the ``direct`` kind's is ``scratch`` (the
registered task, then a comfort stage), and ``plain`` (``<algo>.yml``) trains it on the
registered task alone.

An ``AgentSpec`` is a kind with its settings: the correction's bounds (``Correction``) for the
kinds with a correction, the plan actions' ranges (``PlanSpace``) for the kinds with a plan. It
is what ``config.json`` records under ``agent``, ``correction`` and ``plan``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from agents.plan_residual import PlanSpace
from agents.residual import Correction


@dataclass(frozen=True)
class AgentKind:
    name: str
    preset: str
    """the kind's default preset (``agents.config.preset_path``)"""
    correction: bool
    """the policy corrects the paper controller's action at every step"""
    plan: bool
    """the policy chooses the paper controller's plan at each shift's first step"""
    shift_steps: bool
    """one training step is one whole shift (PlanBanditVectorEnv)"""


KINDS: dict[str, AgentKind] = {k.name: k for k in (
    AgentKind("direct", "scratch", correction=False, plan=False, shift_steps=False),
    AgentKind("residual", "residual", correction=True, plan=False, shift_steps=False),
    AgentKind("plan", "plan", correction=False, plan=True, shift_steps=True),
    AgentKind("plan+residual", "plan_residual", correction=True, plan=True, shift_steps=False),
)}


@dataclass(frozen=True)
class AgentSpec:
    """A kind with its settings; ``correction`` and ``plan`` are set exactly for the kinds that have them."""

    kind: str
    correction: Correction | None = None
    plan: PlanSpace | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown agent kind {self.kind!r}; known: {', '.join(KINDS)}")
        kind = KINDS[self.kind]
        for what, wanted, value in (("correction", kind.correction, self.correction), ("plan", kind.plan, self.plan)):
            if wanted and value is None:
                raise ValueError(f"a {self.kind} agent needs its {what} settings")
            if not wanted and value is not None:
                raise ValueError(f"a {self.kind} agent has no {what}")

    @property
    def shift_steps(self) -> bool:
        return KINDS[self.kind].shift_steps

    def wrapper(self) -> Callable[[Any], Any] | None:
        """The env wrapper the agent acts through step by step (in evaluation, and in training
        for the kinds whose step is 10 ms), around a fresh ``PaperController`` per wrapped env;
        None for the kinds that act on the env itself."""
        if self.plan is not None:
            from agents.plan_residual import PlanVectorEnv

            return lambda venv: PlanVectorEnv(venv, self.plan, self.correction)
        if self.correction is not None:
            from agents.residual import ResidualVectorEnv
            from baselines import PaperController

            c = self.correction
            return lambda venv: ResidualVectorEnv(venv, PaperController(), c.scale, c.throttle_share)
        return None

    def training_env(self, venv: Any) -> Any:
        """The vector env the agent trains on: ``venv`` through the agent's wrapper; for the
        ``plan`` kind, posed as a bandit (one step per shift)."""
        if self.shift_steps:
            from agents.plan import PlanBanditVectorEnv

            return PlanBanditVectorEnv(venv, self.plan)
        wrap = self.wrapper()
        return wrap(venv) if wrap is not None else venv

    def to_config(self) -> dict[str, Any]:
        """The ``agent``, ``correction`` and ``plan`` entries of config.json."""
        correction = None if self.correction is None else {"scale": self.correction.scale,
                                                           "throttle_share": self.correction.throttle_share}
        plan = None if self.plan is None else {"tempo_range": list(self.plan.tempo_range),
                                               "release_max": self.plan.release_max}
        return {"agent": self.kind, "correction": correction, "plan": plan}

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> AgentSpec:
        """The spec ``to_config`` wrote (``ValueError`` for entries it cannot have written)."""
        correction, plan = config.get("correction"), config.get("plan")
        try:
            return cls(config.get("agent"),
                       None if correction is None else Correction(**correction),
                       None if plan is None else PlanSpace(**plan))
        except TypeError as e:
            raise ValueError(f"malformed correction or plan settings ({e})") from None
