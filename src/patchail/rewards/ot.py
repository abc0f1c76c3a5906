"""Optimal-transport rewards of ROT (Haldar et al., 2022): trajectory matching by entropic OT.

An agent trajectory ``x`` (``T`` embeddings) is matched to an expert trajectory ``y`` (``T_E``
embeddings) by the entropic optimal-transport plan between their uniform distributions; each
agent step's reward is minus its transport cost, ``r_t = -sum_j P_tj C_tj``. One function each:
the cost, the plan (Sinkhorn iterations of the POT library, as ROT's code), and the rewards
against the closest of several expert trajectories.
"""

from __future__ import annotations

import ot
import torch
import torch.nn.functional as F


def cosine_cost(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """``C_ij = 1 - cos(x_i, y_j)`` of embeddings ``(N, D)`` and ``(M, D)`` -> ``(N, M)`` in [0, 2]."""
    return 1.0 - F.normalize(x.float(), dim=1) @ F.normalize(y.float(), dim=1).T


def sinkhorn_plan(cost: torch.Tensor, eps: float = 0.01, iters: int = 100) -> torch.Tensor:
    """The entropic OT plan ``P`` ``(N, M)`` between uniform weights ``1/N`` and ``1/M`` for ``cost``:
    ``argmin_P <P, C> - eps H(P)`` with ``P 1 = 1/N`` and ``P^T 1 = 1/M``, by at most ``iters``
    Sinkhorn-Knopp iterations of the Python Optimal Transport library (``ot.sinkhorn``, its torch
    backend: the plan is computed on ``cost``'s device, in float64 so that ``exp(-C / eps)``
    does not underflow at ROT's ``eps = 0.01``). Like ROT, it takes the plan reached after
    ``iters`` iterations whether or not POT calls it converged."""
    n, m = cost.shape
    c = cost.double()
    a = torch.full((n,), 1.0 / n, dtype=c.dtype, device=c.device)
    b = torch.full((m,), 1.0 / m, dtype=c.dtype, device=c.device)
    return ot.sinkhorn(a, b, c, eps, numItermax=iters, warn=False).to(cost.dtype)


def ot_rewards(agent: torch.Tensor, experts: list[torch.Tensor], eps: float = 0.01,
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
