"""Optimal-transport rewards of ROT (Haldar et al., 2022): trajectory matching by entropic OT.

An agent trajectory ``x`` (``T`` embeddings) is matched to an expert trajectory ``y`` (``T_E``
embeddings) by the entropic optimal-transport plan between their uniform distributions; each
agent step's reward is minus its transport cost, ``r_t = -sum_j P_tj C_tj``. One function each:
the cost, the plan (Sinkhorn iterations in the log domain, for small ``eps``), and the rewards
against the closest of several expert trajectories.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def cosine_cost(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """``C_ij = 1 - cos(x_i, y_j)`` of embeddings ``(N, D)`` and ``(M, D)`` -> ``(N, M)`` in [0, 2]."""
    return 1.0 - F.normalize(x.float(), dim=1) @ F.normalize(y.float(), dim=1).T


def sinkhorn_plan(cost: torch.Tensor, eps: float = 0.05, iters: int = 100) -> torch.Tensor:
    """The entropic OT plan ``P`` ``(N, M)`` between uniform weights ``1/N`` and ``1/M`` for ``cost``:
    ``argmin_P <P, C> - eps H(P)`` with ``P 1 = 1/N`` and ``P^T 1 = 1/M``, by ``iters`` Sinkhorn
    updates of the dual potentials ``f``, ``g`` (log domain: stable for small ``eps``). The
    column marginals are exact after the last update, the row marginals converge with ``iters``."""
    n, m = cost.shape
    c = cost.double()
    like = {"dtype": c.dtype, "device": c.device}
    log_a, log_b = torch.full((n,), -math.log(n), **like), torch.full((m,), -math.log(m), **like)
    f, g = torch.zeros(n, **like), torch.zeros(m, **like)
    for _ in range(iters):
        f = eps * (log_a - torch.logsumexp((g[None, :] - c) / eps, dim=1))
        g = eps * (log_b - torch.logsumexp((f[:, None] - c) / eps, dim=0))
    return torch.exp((f[:, None] + g[None, :] - c) / eps).to(cost.dtype)


def ot_rewards(agent: torch.Tensor, experts: list[torch.Tensor], eps: float = 0.05,
               iters: int = 100) -> tuple[torch.Tensor, int]:
    """Per-step rewards ``(T,)`` of an agent trajectory's embeddings ``(T, D)``: ``-sum_j P_tj C_tj``
    against the expert trajectory (of ``experts``, each ``(T_E, D)``) whose total transport cost
    ``sum P * C`` is lowest, and that trajectory's index."""
    best, best_cost, best_rewards = -1, float("inf"), None
    for k, expert in enumerate(experts):
        cost = cosine_cost(agent, expert)
        transport = sinkhorn_plan(cost, eps, iters) * cost
        total = float(transport.sum())
        if total < best_cost:
            best, best_cost, best_rewards = k, total, -transport.sum(1)
    return best_rewards, best
