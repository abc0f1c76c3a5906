"""Does the `paper` preset's patch discriminator learn? Its network, penalty and optimiser at 84 px,
on CPU, on the walker_walk bundled demos against frames of a uniform random policy.

    .venv/bin/python benchmarks/paper_disc_check.py                       # 200 steps per form, batch 8: 5 min
    .venv/bin/python benchmarks/paper_disc_check.py --steps 300 --batch 32 --magnitude-batch 128

1. Magnitudes at initialisation (``--magnitude-batch``, the paper's 128 expert + 128 agent
   samples by default): the patch loss (Eq. 4), each penalty form and its share of loss +
   penalty, for PyTorch's default initialisation and the authors' orthogonal one.
2. Training: for each form (``authors`` on the sum, the `paper` preset's; ``two-sided`` on the
   sum; ``one-sided`` on the mean), a fresh discriminator of the preset (same seed) takes
   ``--steps`` steps of ``update_discriminator`` (augmentation, Eq. 4, penalty, Adam at the
   preset's learning rate) on ``--batch`` expert and ``--batch`` agent (s, s') pairs. Every 20
   steps it prints the loss, the expert and agent accuracy (D > 1/2 on expert patches, D < 1/2
   on agent patches) and the penalty, each a mean over those 20 steps. ln 4 = 1.386 is the loss
   of D = 1/2 everywhere.

The numbers in docs/benchmarks.md and docs/rewards.md come from this script; it names the CPU.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import numpy as np
import torch

from patchail.agents import make_agent

FORMS = [("authors", "sum"), ("two-sided", "sum"), ("one-sided", "mean")]


def expert_pairs(cfg) -> tuple[torch.Tensor, torch.Tensor]:
    """Every (s, s') pair of the task's bundled demos, rendered as the preset renders: ``(N, 3k, H, W)`` x 2."""
    from patchail.demos import demo_replay, load_demos
    from patchail.demos.bundled import bundled_demos_path

    demos = load_demos(bundled_demos_path(cfg.task), task=cfg.task)
    buf = demo_replay(demos, image_size=cfg.image_size, action_repeat=cfg.action_repeat, frame_stack=cfg.frame_stack,
                      fast_render=cfg.fast_render, check=False)
    batch = buf.gather(np.arange(buf.num_steps - 1), next_obs_1=True)
    keep = ~np.asarray(batch.discount == 0)  # no pair across an episode's end
    return batch.obs[keep], batch.next_obs_1[keep]


def random_pairs(cfg, episodes: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(s, s') pairs of ``episodes`` episodes of a uniform random policy."""
    from patchail.envs import make_env

    env = make_env(cfg.task, seed=seed, action_repeat=cfg.action_repeat, frame_stack=cfg.frame_stack,
                   image_size=cfg.image_size, fast_render=cfg.fast_render)
    rng = np.random.default_rng(seed)
    obs_list, next_list = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        while True:
            next_obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            obs_list.append(obs)
            next_list.append(next_obs)
            obs = next_obs
            if terminated or truncated:
                break
    env.close()
    return torch.from_numpy(np.stack(obs_list)), torch.from_numpy(np.stack(next_list))


def magnitudes(cfg, obs_shape, action_dim, expert, agent_data, batch: int, seed: int) -> list[tuple]:
    """Rows (init, form, output, loss, penalty, share) at initialisation on one batch."""
    from patchail.augment import disc_augment
    from patchail.rewards import gradient_penalty, patch_discriminator_loss

    g = torch.Generator().manual_seed(seed)
    ie, ia = (torch.randint(0, len(d[0]), (batch,), generator=g) for d in (expert, agent_data))
    rows = []
    for init in ("default", "orthogonal"):
        agent = make_agent(obs_shape, action_dim, cfg.replace(disc_init=init))
        xe = agent.pixel_pairs(expert[0][ie], expert[1][ie])
        xa = agent.pixel_pairs(agent_data[0][ia], agent_data[1][ia])
        xe, xa = disc_augment(xe, cfg.disc_aug, g), disc_augment(xa, cfg.disc_aug, g)
        alpha = torch.rand(batch, generator=g)
        with torch.no_grad():
            loss = patch_discriminator_loss(agent.disc(xe), agent.disc(xa)).item()
        for form, output in FORMS:
            pen = gradient_penalty(agent.disc, xe, xa, cfg.gp_coef, alpha=alpha, form=form, output=output).item()
            rows.append((init, form, output, loss, pen, pen / (loss + pen)))
    return rows


def train_form(cfg, obs_shape, action_dim, expert, agent_data, form: str, output: str, steps: int, batch: int,
               seed: int, every: int = 20) -> list[tuple]:
    """Rows (step, loss, expert acc, agent acc, penalty, seconds per step), each a mean over ``every`` steps."""
    agent = make_agent(obs_shape, action_dim, cfg.replace(gp_form=form, gp_output=output))
    rng = np.random.default_rng(seed)
    rows, window, start = [], [], time.perf_counter()
    for step in range(1, steps + 1):
        ie, ia = rng.integers(0, len(expert[0]), batch), rng.integers(0, len(agent_data[0]), batch)
        m = agent.update_discriminator(agent.pixel_pairs(expert[0][ie], expert[1][ie]),
                                       agent.pixel_pairs(agent_data[0][ia], agent_data[1][ia]))
        window.append([m["disc/loss"].item(), m["disc/expert_acc"].item(), m["disc/agent_acc"].item(),
                       m["disc/penalty"].item()])
        if step % every == 0:
            now = time.perf_counter()
            rows.append((step, *np.mean(window, 0), (now - start) / every))
            print(f"  {form:9s} {output:4s} step {step:4d}: loss {rows[-1][1]:.4f}  expert acc {rows[-1][2]:.3f}  "
                  f"agent acc {rows[-1][3]:.3f}  penalty {rows[-1][4]:.3g}  ({rows[-1][5]:.2f} s/step)", flush=True)
            window, start = [], now
    return rows


def main() -> None:
    from patchail.agents import make_config
    from patchail.hardware import cpu_info

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="walker_walk")
    parser.add_argument("--steps", type=int, default=200, help="discriminator steps per form (0: magnitudes only)")
    parser.add_argument("--batch", type=int, default=8, help="expert and agent pairs per step (each)")
    parser.add_argument("--magnitude-batch", type=int, default=128, help="samples of the magnitude table (0: skip)")
    parser.add_argument("--random-episodes", type=int, default=2)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: every core)")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = make_config("paper", method="patchail", task=args.task, device="cpu", precision="fp32", seed=args.seed)
    print(f"machine: {cpu_info().describe()}, {os.cpu_count()} cores, torch {torch.__version__} "
          f"({torch.get_num_threads()} threads), Python {platform.python_version()}")
    print(f"paper preset, patchail on {cfg.task}: {cfg.image_size} px, frame stack {cfg.frame_stack}, pairs "
          f"{cfg.disc_pair}, width {cfg.disc_width}, disc_lr {cfg.disc_lr}, gp_coef {cfg.gp_coef}, "
          f"gp_form {cfg.gp_form}/{cfg.gp_output}, init {cfg.disc_init}, augmentation {cfg.disc_aug}")
    t = time.perf_counter()
    expert = expert_pairs(cfg)
    agent_data = random_pairs(cfg, args.random_episodes, seed=args.seed)
    print(f"data: {len(expert[0])} expert pairs (bundled demos), {len(agent_data[0])} random-policy pairs "
          f"({time.perf_counter() - t:.0f} s to render)")
    obs_shape, action_dim = tuple(expert[0].shape[1:]), 6 if args.task.startswith("walker") else 1
    if args.magnitude_batch:
        print(f"\n## At initialisation, batch {args.magnitude_batch} + {args.magnitude_batch} "
              f"(share = penalty / (loss + penalty); ln 4 = {math.log(4):.4f})\n")
        print("| init | gp_form | gp_output | patch loss | penalty | share of the loss |\n|---|---|---|---|---|---|")
        for init, form, output, loss, pen, share in magnitudes(cfg, obs_shape, action_dim, expert, agent_data,
                                                                args.magnitude_batch, args.seed):
            print(f"| {init} | {form} | {output} | {loss:.4f} | {pen:.3g} | {100 * share:.2f} % |", flush=True)
    if args.steps < 20:
        return
    results = {}
    for form, output in FORMS:
        print(f"\ntraining with gp_form={form} gp_output={output}, batch {args.batch} + {args.batch}")
        results[(form, output)] = train_form(cfg, obs_shape, action_dim, expert, agent_data, form, output,
                                             args.steps, args.batch, args.seed)
    print(f"\n## {args.steps} steps at batch {args.batch} + {args.batch}: means over each 20 steps\n")
    print("| step | " + " | ".join(f"{f}/{o}: loss, acc E, acc π, penalty" for f, o in FORMS) + " |")
    print("|---|" + "---|" * len(FORMS))
    for i in range(len(results[FORMS[0]])):
        cells = [f"{r[1]:.3f}, {r[2]:.2f}, {r[3]:.2f}, {r[4]:.2g}" for r in (results[k][i] for k in FORMS)]
        print(f"| {results[FORMS[0]][i][0]} | " + " | ".join(cells) + " |")
    per_step = {k: np.mean([r[5] for r in v]) for k, v in results.items()}
    print("\nseconds per step: " + ", ".join(f"{f}/{o} {s:.2f}" for (f, o), s in per_step.items()))


if __name__ == "__main__":
    main()
