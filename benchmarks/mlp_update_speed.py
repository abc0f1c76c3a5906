"""Time one Adam update of a state expert's 3-layer MLP (batch 256, one thread): fp32 vs bf16 autocast.

Why: the cost of a wider state expert (``--set hidden_dim=1024``) on this CPU, and whether
``--set precision=bf16`` (AMX) pays for it. Run: ``OMP_NUM_THREADS=1 .venv/bin/python benchmarks/mlp_update_speed.py``.
"""

from __future__ import annotations

import time

import torch


def update_ms(hidden: int, bf16: bool, in_dim: int = 30, batch: int = 256, warmup: int = 30, iters: int = 200) -> float:
    """Mean milliseconds of one forward, backward and fused-Adam step of ``in_dim -> hidden -> hidden -> 1``."""
    net = torch.nn.Sequential(torch.nn.Linear(in_dim, hidden), torch.nn.ReLU(), torch.nn.Linear(hidden, hidden),
                              torch.nn.ReLU(), torch.nn.Linear(hidden, 1))
    opt = torch.optim.Adam(net.parameters(), fused=True)
    x = torch.randn(batch, in_dim)
    for i in range(warmup + iters):
        if i == warmup:
            start = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            loss = net(x).float().pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return (time.perf_counter() - start) / iters * 1e3


def main() -> None:
    torch.set_num_threads(1)
    base = update_ms(256, bf16=False)
    print("| hidden | precision | ms per update | x of 256 fp32 |")
    print("|---|---|---|---|")
    for hidden in (256, 1024):
        for bf16 in (False, True):
            ms = base if (hidden, bf16) == (256, False) else update_ms(hidden, bf16)
            print(f"| {hidden} | {'bf16' if bf16 else 'fp32'} | {ms:.2f} | {ms / base:.1f} |")


if __name__ == "__main__":
    main()
