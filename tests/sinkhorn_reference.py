"""A log-domain Sinkhorn written out in full: the reference the POT-based plan is checked against.

Dual potentials ``f``, ``g`` of ``argmin_P <P, C> - eps H(P)`` between uniform weights, updated
``iters`` times, ``f`` first; ``P = exp((f_i + g_j - C_ij) / eps)``.
"""

import math

import torch


def log_domain_sinkhorn(cost: torch.Tensor, eps: float, iters: int) -> torch.Tensor:
    n, m = cost.shape
    c = cost.double()
    log_a, log_b = torch.full((n,), -math.log(n), dtype=c.dtype), torch.full((m,), -math.log(m), dtype=c.dtype)
    f, g = torch.zeros(n, dtype=c.dtype), torch.zeros(m, dtype=c.dtype)
    for _ in range(iters):
        f = eps * (log_a - torch.logsumexp((g[None, :] - c) / eps, dim=1))
        g = eps * (log_b - torch.logsumexp((f[:, None] - c) / eps, dim=0))
    return torch.exp((f[:, None] + g[None, :] - c) / eps)


def reference_ot_rewards(agent: torch.Tensor, experts: list[torch.Tensor], eps: float, iters: int) -> torch.Tensor:
    """``-sum_j P_tj C_tj`` against the expert of lowest total transport cost, with the plan above."""
    best, best_rewards = float("inf"), None
    for expert in experts:
        cost = (1.0 - torch.nn.functional.normalize(agent.double(), dim=1)
                @ torch.nn.functional.normalize(expert.double(), dim=1).T)
        transport = log_domain_sinkhorn(cost, eps, iters) * cost
        if float(transport.sum()) < best:
            best, best_rewards = float(transport.sum()), -transport.sum(1)
    return best_rewards
