"""A PPO policy whose plan actions count only at the step that uses them.

With plan actions (``agents/residual.py``) the action's last entries set the base
controller's plan at the first step of a shift and are ignored after it. SB3's Gaussian
policy still scores them at every step, so each shift's ~60 ignored samples add noise, and
no signal, to the gradient of the plan head and its standard deviation.
``PlanMaskedPolicy`` sums the log-probability and entropy of the plan entries only where the
observation's last entry, the residual env's "plan pending" flag (``plan_flag=True``), is set,
and of the correction entries everywhere. With the flag off, a step's probability ratio no
longer depends on the plan head, which then learns from its decision steps alone.
"""

from __future__ import annotations

from typing import Any

import torch as th
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy


class _MaskedDiagGaussian(DiagGaussianDistribution):
    """A diagonal Gaussian whose log-probability and entropy sum the entries ``mask`` (B, D) selects."""

    mask: th.Tensor

    def log_prob(self, actions: th.Tensor) -> th.Tensor:
        return (self.distribution.log_prob(actions) * self.mask).sum(dim=1)

    def entropy(self) -> th.Tensor:
        return (self.distribution.entropy() * self.mask).sum(dim=1)


class PlanMaskedPolicy(ActorCriticPolicy):
    """``MlpPolicy`` with the last ``n_plan`` action entries masked by the observation's last entry."""

    def __init__(self, *args: Any, n_plan: int = 1, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        action_dim = int(self.action_space.shape[0])
        if not 0 < n_plan < action_dim:
            raise ValueError(f"n_plan must be in [1, {action_dim - 1}], got {n_plan!r}")
        self.n_plan = n_plan
        self.action_dist = _MaskedDiagGaussian(action_dim)
        self._pending = th.ones(1, 1)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "n_plan": self.n_plan}

    def _read_flag(self, obs: th.Tensor) -> None:
        # The threshold 0.5 holds for the raw flag (0/1) and for a normalized one too.
        self._pending = (obs[:, -1:] > 0.5).to(th.float32)

    def forward(self, obs: th.Tensor, deterministic: bool = False) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        self._read_flag(obs)
        return super().forward(obs, deterministic)

    def evaluate_actions(self, obs: th.Tensor, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor | None]:
        self._read_flag(obs)
        return super().evaluate_actions(obs, actions)

    def get_distribution(self, obs: th.Tensor) -> Any:
        self._read_flag(obs)
        return super().get_distribution(obs)

    def _get_action_dist_from_latent(self, latent_pi: th.Tensor) -> DiagGaussianDistribution:
        dist = super()._get_action_dist_from_latent(latent_pi)
        keep = th.ones(latent_pi.shape[0], self.action_space.shape[0], dtype=latent_pi.dtype)
        keep[:, -self.n_plan:] = self._pending
        dist.mask = keep
        return dist
