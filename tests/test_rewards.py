"""The paper's equations against hand-computed values on tiny tensors."""

import math

import numpy as np
import pytest
import torch

import patchail
from patchail.rewards import (EncoderDiscriminator, LatentDiscriminator, PatchDiscriminator, aggregate_patch_rewards, gradient_penalty,
                              patch_discriminator_loss, patch_distribution, patch_grid, patch_similarity,
                              patchail_b_reward, patchail_w_reward, reward_from_logits)


@pytest.mark.parametrize("kernel,patches,rf", [(4, 39, 22), (2, 46, 8), (3, 42, 15), (5, 35, 29), (8, 25, 50), (1, 84, 1)])
def test_patch_grid_and_receptive_field_match_paper(kernel, patches, rf):
    disc = PatchDiscriminator(18, kernel_size=kernel)
    assert patch_grid(disc, 84) == (patches, rf)
    out = disc(torch.zeros(2, 18, 84, 84, dtype=torch.uint8))
    assert out.shape == (2, patches, patches)


@pytest.mark.parametrize("kernel", [4, 1])
def test_uint8_pixels_give_the_logits_of_the_same_float_pixels(kernel):
    # uint8 input takes a fused path (x - 127.5 into weights / 255), padding included
    torch.manual_seed(0)
    disc = PatchDiscriminator(6, kernel_size=kernel)
    x = torch.randint(0, 256, (3, 6, 20, 20), dtype=torch.uint8)
    with torch.no_grad():
        ref = disc(x.float())
        torch.testing.assert_close(disc(x), ref, rtol=1e-5, atol=1e-6)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = disc(x).float()
    assert (low - ref).abs().max() < 0.05 * ref.abs().max()


def test_atari_variant():
    disc = PatchDiscriminator(8, variant="atari")
    assert patch_grid(disc, 84) == (19, 34)
    assert disc(torch.zeros(1, 8, 84, 84)).shape == (1, 19, 19)


def test_disc_strides_replace_the_domains_strides():
    # DMC at 64 px: 64 -> 32 -> 31 -> 30 -> 29 (kernel 4, padding 1, strides 2,1,1,1);
    # strides 2,2,1,1: 64 -> 32 -> 16 -> 15 -> 14, receptive field 4 + 3*2 + 3*4 + 3*4 = 34
    assert patch_grid(PatchDiscriminator(3), 64) == (29, 22)
    disc = PatchDiscriminator(3, strides=(2, 2, 1, 1))
    assert patch_grid(disc, 64) == (14, 34)
    assert disc(torch.zeros(2, 3, 64, 64, dtype=torch.uint8)).shape == (2, 14, 14)
    with pytest.raises(ValueError, match="four integers"):
        PatchDiscriminator(3, strides=(2, 2))
    # kernel 1 is the pixel-level ablation: one patch per pixel whatever the strides
    assert patch_grid(PatchDiscriminator(3, kernel_size=1, strides=(2, 2, 1, 1)), 64) == (64, 1)


def test_patch_methods_build_the_configured_discriminator():
    from patchail.agents import make_agent
    from patchail.agents import make_config

    cfg = make_config("smoke", method="patchail", disc_strides="2,2,1,1")
    agent = make_agent((9, cfg.image_size, cfg.image_size), 1, cfg)
    assert [layer.stride for layer in agent.disc.layers] == [2, 2, 1, 1]
    assert [layer.stride for layer in make_agent((9, cfg.image_size, cfg.image_size), 1,
                                                 make_config("smoke", method="patchail")).disc.layers] == [2, 1, 1, 1]


def test_patch_box_is_the_true_receptive_field():
    # Perturb one pixel: exactly the patches whose box contains it change.
    torch.manual_seed(0)
    disc = PatchDiscriminator(3, kernel_size=4).double()
    geo = disc.geometry(32)
    x = torch.rand(1, 3, 32, 32, dtype=torch.float64) * 255
    base = disc(x)[0]
    y = x.clone()
    y[0, :, 17, 9] += 50.0
    changed = (disc(y)[0] - base).abs() > 0
    expected = torch.zeros_like(changed)
    for i in range(geo.grid):
        for j in range(geo.grid):
            top, left, bottom, right = geo.patch_box(i, j)
            expected[i, j] = top <= 17 < bottom and left <= 9 < right
    assert torch.equal(changed, expected)


def test_public_api_is_top_level():
    assert patchail.PatchDiscriminator is PatchDiscriminator
    assert patchail.patch_grid is patch_grid and patchail.gradient_penalty is gradient_penalty
    with pytest.raises(AttributeError):
        patchail.not_a_thing  # noqa: B018


def test_eq4_patch_loss_by_hand():
    ze = torch.tensor([[[0.0, 2.0]]])  # (1, 1, 2)
    za = torch.tensor([[[-1.0, 1.0]]])
    sig = lambda v: 1 / (1 + math.exp(-v))  # noqa: E731
    expert = -(math.log(sig(0.0)) + math.log(sig(2.0))) / 2
    agent = -(math.log(1 - sig(-1.0)) + math.log(1 - sig(1.0))) / 2
    assert patch_discriminator_loss(ze, za).item() == pytest.approx(expert + agent, rel=1e-6)


def test_reward_transforms_by_hand():
    z = torch.tensor([-2.0, 0.0, 3.0])
    d = torch.sigmoid(z)
    torch.testing.assert_close(reward_from_logits(z, "airl"), torch.log(d) - torch.log(1 - d))
    torch.testing.assert_close(reward_from_logits(z, "gail"), -torch.log(1 - d))
    torch.testing.assert_close(reward_from_logits(z, "logd"), torch.log(d))
    with pytest.raises(ValueError, match="reward kind"):
        reward_from_logits(z, "wasserstein")


def test_aggregations_by_hand():
    r = torch.tensor([[[1.0, 5.0, 2.0], [0.0, 3.0, 4.0], [9.0, -1.0, 6.0]]])
    assert aggregate_patch_rewards(r, "mean").item() == pytest.approx(29 / 9)
    assert aggregate_patch_rewards(r, "max").item() == 9.0
    assert aggregate_patch_rewards(r, "min").item() == -1.0
    assert aggregate_patch_rewards(r, "median").item() == 3.0
    assert aggregate_patch_rewards(torch.zeros(4, 5, 5)).shape == (4,)


def test_patch_distribution_sums_to_one():
    z = torch.randn(3, 5, 5)
    d = patch_distribution(z)
    torch.testing.assert_close(d.flatten(1).sum(1), torch.ones(3))
    torch.testing.assert_close(d[0], torch.sigmoid(z[0]) / torch.sigmoid(z[0]).sum())


def test_similarity_mean_by_hand():
    za = torch.tensor([[[0.0, 1.0]]])
    ze = torch.tensor([[[2.0, -1.0]], [[0.0, 0.0]]])
    p = torch.sigmoid(za[0, 0]) / torch.sigmoid(za[0, 0]).sum()
    m = torch.sigmoid(ze).mean(0)[0]
    q = m / m.sum()
    kl = (p * torch.log(p / q)).sum()
    assert patch_similarity(za, ze, "mean").item() == pytest.approx(math.exp(-kl.item()), rel=1e-6)


def test_similarity_nearest_by_hand():
    za = torch.tensor([[[0.0, 1.0]]])
    ze = torch.tensor([[[2.0, -1.0]], [[0.0, 1.1]]])
    p = torch.sigmoid(za[0, 0]) / torch.sigmoid(za[0, 0]).sum()
    kls = []
    for e in ze:
        q = torch.sigmoid(e[0]) / torch.sigmoid(e[0]).sum()
        kls.append((p * torch.log(p / q)).sum().item())
    assert patch_similarity(za, ze, "nearest").item() == pytest.approx(math.exp(-min(kls)), rel=1e-6)


def test_similarity_is_one_iff_distributions_match():
    z = torch.randn(4, 6, 6)
    torch.testing.assert_close(patch_similarity(z[:1], z[:1].repeat(3, 1, 1), "mean"), torch.ones(1))
    torch.testing.assert_close(patch_similarity(z, z, "nearest"), torch.ones(4))
    other = patch_similarity(z, torch.randn(5, 6, 6) * 3, "mean")
    assert (other < 1).all() and (other > 0).all()


def test_eq9_eq10_by_hand():
    sim, agg = torch.tensor([0.5, 1.0]), torch.tensor([2.0, -1.0])
    torch.testing.assert_close(patchail_w_reward(sim, agg, lam=1.3), torch.tensor([1.3, -1.3]))
    torch.testing.assert_close(patchail_b_reward(sim, agg, lam=0.5), torch.tensor([2.25, -0.5]))


def test_gradient_penalty_linear_discriminator_by_hand():
    # For z(x) = sum(w * x) on a 1-patch output, grad = w everywhere: penalty = coef (||w|| - 1)^2,
    # whatever the interpolation weights.
    w = torch.full((1, 2, 2), 0.75)
    disc = lambda x: (x * w).flatten(1).sum(1).view(-1, 1, 1)  # noqa: E731
    e = torch.full((3, 1, 2, 2), 200.0)
    a = torch.zeros(3, 1, 2, 2)
    gp = gradient_penalty(disc, e, a, coef=10.0, one_sided=False)
    assert gp.item() == pytest.approx(10.0 * (w.norm().item() - 1.0) ** 2, rel=1e-6)  # ||w|| = 1.5
    assert gradient_penalty(disc, e, a, coef=10.0).item() == pytest.approx(10.0 * 0.5 ** 2, rel=1e-6)
    small = lambda x: (x * 0.25).flatten(1).sum(1)  # noqa: E731  (||grad|| = 0.5 < 1)
    assert gradient_penalty(small, e, a).item() == 0.0
    assert gradient_penalty(small, e, a, one_sided=False).item() == pytest.approx(10.0 * 0.25, rel=1e-6)


def test_gradient_penalty_forms_and_outputs_by_hand():
    # every one of the 2 x 2 patch logits is sum(w * x): the gradient of their sum is 4 w, of their mean w
    w = torch.full((1, 2, 2), 0.25)  # ||w|| = 0.5
    disc = lambda x: (x * w).flatten(1).sum(1).view(-1, 1, 1).expand(-1, 2, 2)  # noqa: E731
    e, a = torch.ones(3, 1, 2, 2), torch.zeros(3, 1, 2, 2)
    g_mean = w.norm().item()
    g_sum = 4 * g_mean
    pen, norm = gradient_penalty(disc, e, a, coef=10.0, form="two-sided", output="sum", return_norm=True)
    assert norm.item() == pytest.approx(g_sum) and pen.item() == pytest.approx(10.0 * (g_sum - 1) ** 2, rel=1e-6)
    pen, norm = gradient_penalty(disc, e, a, coef=10.0, form="two-sided", output="mean", return_norm=True)
    assert norm.item() == pytest.approx(g_mean) and pen.item() == pytest.approx(10.0 * (g_mean - 1) ** 2, rel=1e-6)
    assert gradient_penalty(disc, e, a, form="one-sided", output="mean").item() == 0.0  # ||g|| = 0.5 < 1
    with pytest.raises(ValueError, match="form must be one of"):
        gradient_penalty(disc, e, a, form="both")


def test_the_paper_penalty_acts_on_a_fresh_patch_discriminator():
    # the gradient of the sum of P*P patch logits is P*P times that of their mean (linearity), so the
    # two-sided penalty on the sum is far from 0 at initialisation, where the one-sided one on the mean is 0
    torch.manual_seed(0)
    disc = PatchDiscriminator(18, kernel_size=4, channels=(8, 16, 32))
    e = torch.randint(0, 256, (4, 18, 32, 32), dtype=torch.uint8)
    a = torch.randint(0, 256, (4, 18, 32, 32), dtype=torch.uint8)
    alpha = torch.rand(4)
    p = disc(e).shape[-1]
    pen_sum, n_sum = gradient_penalty(disc, e, a, alpha=alpha, form="two-sided", output="sum", return_norm=True)
    pen_mean, n_mean = gradient_penalty(disc, e, a, alpha=alpha, form="one-sided", output="mean", return_norm=True)
    assert n_sum.item() == pytest.approx(p * p * n_mean.item(), rel=1e-4)
    assert pen_mean.item() == 0.0 and pen_sum.item() > 1.0


def linear_patch_discriminator(w0: float, w1: float) -> PatchDiscriminator:
    """A kernel-1 PatchDiscriminator on 2 channels whose LeakyReLUs never see a negative input, so
    each patch logit is ``w0 * x0 + w1 * x1 + const`` of its pixel's unit-range values."""
    disc = PatchDiscriminator(2, kernel_size=1, channels=(1, 1, 1))
    with torch.no_grad():
        convs = [m for m in disc.net if isinstance(m, torch.nn.Conv2d)]
        convs[0].weight.copy_(torch.tensor([w0, w1]).view(1, 2, 1, 1))
        for conv in convs[1:]:
            conv.weight.fill_(1.0)
        for conv in convs[:-1]:
            conv.bias.fill_(100.0)  # > |w0| / 2 + |w1| / 2: every pre-activation stays positive
        convs[-1].bias.zero_()
    return disc


def test_authors_penalty_by_hand_on_a_linear_patch_discriminator():
    # z_p = (60 x0 + 120 x1) / 255 + const per pixel p of raw pixels x: the gradient of sum_{i,p} z_p
    # w.r.t. the raw pixels is v = (60, 120) / 255 at every pixel of every sample, whatever alpha.
    # (B, C, H, W) = (3, 2, 2, 2) in row-major memory is b0: 4 x v0, 4 x v1; b1: ...; viewed as 2
    # rows of 12 values: row 0 holds 8 x v0 and 4 x v1, row 1 4 x v0 and 8 x v1. P = 2.
    disc = linear_patch_discriminator(60.0, 120.0)
    e = torch.randint(0, 256, (3, 2, 2, 2), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))
    a = torch.zeros(3, 2, 2, 2, dtype=torch.uint8)
    v0, v1 = 60 / 255, 120 / 255
    n0, n1 = math.sqrt(8 * v0 ** 2 + 4 * v1 ** 2), math.sqrt(4 * v0 ** 2 + 8 * v1 ** 2)
    expected = 10.0 * ((n0 - 1) ** 2 + (n1 - 1) ** 2) / (3 * 2 * 2)
    pen, norm = gradient_penalty(disc, e, a, coef=10.0, alpha=torch.tensor([0.2, 0.5, 0.9]), form="authors",
                                 output="sum", return_norm=True)
    assert pen.item() == pytest.approx(expected, abs=1e-6, rel=1e-6)
    assert norm.item() == pytest.approx(math.sqrt(4 * v0 ** 2 + 4 * v1 ** 2), rel=1e-6)  # per sample, for logs
    # per sample, in the unit-range input, the same network's two-sided penalty is another number
    per_sample = gradient_penalty(disc, e, a, coef=10.0, form="two-sided", output="sum")
    assert per_sample.item() == pytest.approx(10.0 * (255 * math.sqrt(4 * v0 ** 2 + 4 * v1 ** 2) - 1) ** 2, rel=1e-5)


def test_authors_penalty_by_hand_on_interpolates():
    # out(x) = sum_c x_c^2 per pixel: the gradient is 2 x_hat, x_hat = alpha x_E + (1 - alpha) x_pi
    disc = lambda x: (x ** 2).sum(1)  # noqa: E731  (B, C, H, W) -> (B, H, W) patch logits, P = 2
    e = torch.arange(16, dtype=torch.float32).view(2, 2, 2, 2) / 10
    a = torch.full((2, 2, 2, 2), 0.3)
    alpha = torch.tensor([0.5, 0.25])
    x_hat = np.array([0.5 * e[0].numpy() + 0.5 * 0.3, 0.25 * e[1].numpy() + 0.75 * 0.3])  # (B, C, H, W)
    rows = (2 * x_hat).reshape(2, 8)  # C = 2 rows of B * H * W = 8 values of the row-major memory
    expected = 10.0 * ((np.linalg.norm(rows, axis=1) - 1) ** 2).sum() / (2 * 2 * 2)
    got = gradient_penalty(disc, e, a, coef=10.0, alpha=alpha, form="authors", output="sum")
    assert got.item() == pytest.approx(expected, rel=1e-6)
    with pytest.raises(ValueError, match="pixel inputs"):
        gradient_penalty(lambda x: x.sum(1), torch.ones(3, 4), torch.zeros(3, 4), form="authors")


def test_authors_penalty_barely_acts_at_the_paper_geometry():
    # 18 channels at 84 px, PyTorch's default initialisation: the raw-pixel gradient over B * P^2
    # leaves (||row|| - 1)^2 ~ 1 per row, so about coef * 18 / (B * 39^2); the per-sample
    # penalty on the sum holds 1521 logits to norm 1 and is far larger
    torch.manual_seed(0)
    disc = PatchDiscriminator(18)
    g = torch.Generator().manual_seed(1)
    e, a = (torch.randint(0, 256, (8, 18, 84, 84), dtype=torch.uint8, generator=g) for _ in range(2))
    authors = gradient_penalty(disc, e, a, coef=10.0, form="authors", output="sum", generator=g).item()
    two_sided = gradient_penalty(disc, e, a, coef=10.0, form="two-sided", output="sum", generator=g).item()
    assert authors == pytest.approx(10.0 * 18 / (8 * 39 ** 2), rel=0.05)
    assert two_sided > 100 * authors


def test_orthogonal_initialisation_of_the_patch_discriminator():
    disc = PatchDiscriminator(18, init="orthogonal")
    for conv in (m for m in disc.net if isinstance(m, torch.nn.Conv2d)):
        w = conv.weight.detach().flatten(1)  # (out, in * k * k): orthogonal rows of norm sqrt(2)
        torch.testing.assert_close(w @ w.T, 2.0 * torch.eye(w.shape[0]), atol=1e-4, rtol=0)
        assert (conv.bias == 0).all()
    default = PatchDiscriminator(18)
    assert not (default.net[0].bias == 0).all()
    with pytest.raises(ValueError, match="init must be"):
        PatchDiscriminator(18, init="xavier")


def test_one_sided_penalty_gradient_matches_the_full_double_backward():
    # the one-sided penalty builds the double-backward graph only for the samples whose norm
    # exceeds 1; with none, some and all of them active its value and its gradient w.r.t. the
    # weights must equal the formula computed on the whole batch with the graph built
    from patchail.networks import to_unit_range

    torch.manual_seed(0)
    e = torch.randint(0, 256, (6, 3, 16, 16), dtype=torch.uint8)
    a = torch.randint(0, 256, (6, 3, 16, 16), dtype=torch.uint8)
    alpha = torch.rand(6)
    for gain, want_active in ((1.0, "none"), (8.5, "some"), (60.0, "all")):
        torch.manual_seed(1)
        disc = PatchDiscriminator(3, kernel_size=4, channels=(8, 16, 32))
        with torch.no_grad():
            disc.net[0].weight.mul_(gain)
        x_hat = (alpha.view(-1, 1, 1, 1) * to_unit_range(e) + (1 - alpha.view(-1, 1, 1, 1)) * to_unit_range(a))
        x_hat.requires_grad_(True)
        (g,) = torch.autograd.grad(disc.logits_from_scaled(x_hat).flatten(1).sum(1).sum(), x_hat, create_graph=True)
        norm = g.flatten(1).norm(dim=1)
        n_active = int((norm > 1).sum())
        assert {"none": n_active == 0, "some": 0 < n_active < 6, "all": n_active == 6}[want_active], norm
        want = 10.0 * ((norm - 1).clamp_min(0) ** 2).mean()
        want_grads = torch.autograd.grad(want, list(disc.parameters()), allow_unused=True)
        got, got_norm = gradient_penalty(disc, e, a, alpha=alpha, form="one-sided", output="sum", return_norm=True)
        assert got.item() == pytest.approx(want.item(), rel=1e-5, abs=0.0)
        assert got_norm.item() == pytest.approx(norm.mean().item(), rel=1e-5)
        if n_active == 0:
            assert got.item() == 0.0 and not got.requires_grad  # nothing to move
            assert all(w is None or w.abs().max().item() == 0.0 for w in want_grads)
            continue
        got_grads = torch.autograd.grad(got, list(disc.parameters()), allow_unused=True)
        for got_w, want_w in zip(got_grads, want_grads):
            if want_w is None:
                assert got_w is None or got_w.abs().max().item() == 0.0
            else:
                torch.testing.assert_close(got_w, want_w, rtol=1e-3, atol=1e-5 * want_w.abs().max().item() + 1e-6)


@pytest.mark.parametrize("case", ["latent", "patch-mean-bf16"])
def test_one_sided_penalty_on_active_samples_for_callables_and_autocast(case):
    # the same equality for a plain callable on features (the encoder baselines) and for the
    # mean output under bf16 autocast (how the cpu preset calls it on an AMX machine)
    torch.manual_seed(0)
    if case == "latent":
        disc = LatentDiscriminator(10, 16, feature_dim=4, pair=False)
        with torch.no_grad():
            for m in disc.modules():
                if isinstance(m, torch.nn.Linear):
                    m.weight.mul_(3.0)  # norms around 1: some samples active
        e, a = torch.randn(8, 10), torch.randn(8, 10)
        forward, x_of = disc, lambda x: x
        ctx = torch.autocast("cpu", enabled=False)
    else:
        disc = PatchDiscriminator(3, kernel_size=4, channels=(8, 16, 32))
        with torch.no_grad():
            disc.net[0].weight.mul_(120.0)  # mean-output norms around 1
        e = torch.randint(0, 256, (8, 3, 16, 16), dtype=torch.uint8)
        a = torch.randint(0, 256, (8, 3, 16, 16), dtype=torch.uint8)
        from patchail.networks import to_unit_range

        forward, x_of = disc.logits_from_scaled, to_unit_range
        ctx = torch.autocast("cpu", dtype=torch.bfloat16)
    alpha = torch.rand(8)
    with ctx:
        w = alpha.view(-1, *([1] * (e.dim() - 1)))
        x_hat = (w * x_of(e) + (1 - w) * x_of(a)).requires_grad_(True)
        out = forward(x_hat).float()
        out = out.flatten(1).mean(1) if out.dim() > 1 else out
        (g,) = torch.autograd.grad(out.sum(), x_hat, create_graph=True)
        norm = g.flatten(1).norm(dim=1)
        want = 10.0 * ((norm - 1).clamp_min(0) ** 2).mean()
        got = gradient_penalty(disc, e, a, alpha=alpha, form="one-sided", output="mean")
    n_active = int((norm > 1).sum())
    assert 0 < n_active, norm
    assert got.item() == pytest.approx(want.item(), rel=2e-2 if case != "latent" else 1e-5)
    params = [p for p in disc.parameters() if p.requires_grad]
    for got_w, want_w in zip(torch.autograd.grad(got, params, allow_unused=True),
                             torch.autograd.grad(want, params, allow_unused=True)):
        if want_w is None:
            continue
        tol = 5e-2 if case != "latent" else 1e-4
        torch.testing.assert_close(got_w, want_w, rtol=tol, atol=tol * want_w.abs().max().item() + 1e-6)


def test_gradient_penalty_is_per_sample():
    torch.manual_seed(0)
    disc = PatchDiscriminator(6, kernel_size=4)
    e = torch.randint(0, 256, (4, 6, 16, 16), dtype=torch.uint8)
    a = torch.randint(0, 256, (4, 6, 16, 16), dtype=torch.uint8)
    alpha = torch.rand(4)
    batch = gradient_penalty(disc, e, a, alpha=alpha, one_sided=False)
    singles = [gradient_penalty(disc, e[i:i + 1], a[i:i + 1], alpha=alpha[i:i + 1], one_sided=False)
               for i in range(4)]
    assert batch.item() == pytest.approx(torch.stack(singles).mean().item(), rel=1e-5)
    batch.backward()  # differentiable w.r.t. the discriminator's weights
    # every weight gets a gradient (biases of the last layer do not move input gradients)
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in disc.parameters() if p.dim() > 1)


def test_latent_discriminator_shapes():
    disc = LatentDiscriminator(10, 16, feature_dim=4, pair=True)
    assert disc(torch.zeros(5, 20)).shape == (5,)
    single = LatentDiscriminator(10, 16, feature_dim=4, pair=False)
    assert single(torch.zeros(5, 10)).shape == (5,)


def test_encoder_discriminator_encodes_each_observation_alike():
    disc = EncoderDiscriminator(9, 32, hidden_dim=16, feature_dim=4, channels=8, pair=True)
    s = torch.randint(0, 256, (3, 9, 32, 32), dtype=torch.uint8)
    s2 = torch.randint(0, 256, (3, 9, 32, 32), dtype=torch.uint8)
    z = disc(torch.cat([s, s2], 1))
    assert z.shape == (3,)
    # same features per observation: the pair's logit is the latent head on the two encodings
    h = torch.cat([disc.encoder(s), disc.encoder(s2)], 1)
    torch.testing.assert_close(z, disc.latent(h))
    x = torch.cat([s, s2], 1).float()
    torch.testing.assert_close(disc.logits_from_scaled(x / 255.0 - 0.5), z, rtol=1e-4, atol=1e-4)


def test_patch_discriminator_tells_expert_from_random_frames(tmp_path):
    from patchail.demos import demo_replay, load_demos
    from patchail.demos.bundled import bundled_demos_path
    from patchail.envs import make_env
    from patchail.networks import random_shift

    torch.manual_seed(0)
    size, repeat = 32, 2
    # the default frame cache: the smoke runs of the other tests render these same frames
    expert = demo_replay(load_demos(bundled_demos_path("cartpole_swingup")), image_size=size, action_repeat=repeat,
                         fast_render=True, check=False)
    env = make_env("cartpole_swingup", seed=5, image_size=size, action_repeat=repeat, fast_render=True)
    rng = np.random.default_rng(0)
    obs, _ = env.reset()
    pairs = []
    for _ in range(600):
        nxt, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 1))
        pairs.append(np.concatenate([obs, nxt]))
        obs = env.reset()[0] if term or trunc else nxt
    random_pairs = torch.from_numpy(np.stack(pairs))
    train_r, test_r = random_pairs[:500], random_pairs[500:]

    def expert_pairs(n):
        b = expert.sample(n, next_obs_1=True)
        return torch.cat([b.obs, b.next_obs_1], dim=1)

    disc = PatchDiscriminator(18, kernel_size=4, channels=(16, 32, 64))  # half width: a quarter of the compute
    opt = torch.optim.Adam(disc.parameters(), lr=3e-4)
    bce = []
    for step in range(300):
        e = random_shift(expert_pairs(32), 2)
        a = random_shift(train_r[torch.randint(0, 500, (32,))], 2)
        loss = patch_discriminator_loss(disc(e), disc(a))
        total = loss + gradient_penalty(disc, e, a)
        opt.zero_grad()
        total.backward()
        opt.step()
        bce.append(loss.item())
    # Eq. 4 falls (slowly: background patches look alike in both sets and stay near log 4)
    assert np.mean(bce[-20:]) < np.mean(bce[:20])
    # Expert episodes start hanging down like random ones; judge the balancing phase (agent steps
    # 250..499 of each 500-step episode), which no random policy reaches.
    late = np.concatenate([np.arange(250, 500) + ep * 501 for ep in range(10)])
    b = expert.gather(np.random.default_rng(1).choice(late, 200, replace=False), next_obs_1=True)
    with torch.no_grad():
        r_expert = aggregate_patch_rewards(disc(torch.cat([b.obs, b.next_obs_1], 1)))
        r_random = aggregate_patch_rewards(disc(test_r))  # held-out random-policy pairs
    # ranking: the probability that an expert pair is rewarded above a random one (AUC)
    auc = (r_expert[:, None] > r_random[None, :]).float().mean().item()
    assert auc > 0.9, (auc, r_expert.mean().item(), r_random.mean().item())
