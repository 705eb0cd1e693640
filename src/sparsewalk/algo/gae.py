"""Generalised advantage estimation with separate termination and truncation."""

from __future__ import annotations

import torch


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    dones: torch.Tensor,
    last_values: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns, both (T, N).

    Args:
        rewards: (T, N). Truncated steps must already include the bootstrap ``gamma * V(s_final)``.
        values: (T, N) V(s_t).
        dones: (T, N) 1 where the episode ended after step t (terminated or truncated).
        last_values: (N,) V(s_T) of the observation after the last step.
    """
    T = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    gae = torch.zeros_like(last_values)
    for t in reversed(range(T)):
        next_v = last_values if t == T - 1 else values[t + 1]
        not_done = 1.0 - dones[t].float()
        delta = rewards[t] + gamma * next_v * not_done - values[t]
        gae = delta + gamma * lam * not_done * gae
        adv[t] = gae
    return adv, adv + values
