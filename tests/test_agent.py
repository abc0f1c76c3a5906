import io

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from patchail.agents import DrQV2Agent, sample_clipped
from patchail.agents import make_config
from patchail.config import parse_schedule
from patchail.data import random_replay_batch
from patchail.networks import Encoder, random_shift, scaled_first_conv, to_unit_range


def small_cfg(**kw):
    return make_config("smoke", **kw)


def fixed_batch(b=32, size=32, a=1, seed=0):
    return random_replay_batch(b, (9, size, size), a, seed=seed)


def test_encoder_geometry_matches_paper():
    enc = Encoder(9, 84)
    assert enc.feature_map == (32, 35, 35) and enc.repr_dim == 39200
    out = enc(torch.zeros(2, 9, 84, 84, dtype=torch.uint8))
    assert out.shape == (2, 39200)


@pytest.mark.parametrize("size,strides,side", [(64, (2, 1, 1, 1), 25), (64, (2, 2, 1, 1), 11), (84, (2, 2, 1, 1), 16),
                                               (23, (2, 2, 1, 1), 1)])
def test_encoder_strides_set_the_feature_map(size, strides, side):
    # by hand: 64 -> 31 -> 15 -> 13 -> 11 and 84 -> 41 -> 20 -> 18 -> 16 with strides 2,2,1,1
    enc = Encoder(9, size, strides=strides)
    assert enc.feature_map == (32, side, side) and enc.repr_dim == 32 * side * side
    assert enc(torch.zeros(2, 9, size, size, dtype=torch.uint8)).shape == (2, 32 * side * side)
    assert [c.stride for c in enc.convs if isinstance(c, torch.nn.Conv2d)] == [(s, s) for s in strides]


def test_learners_build_the_configured_encoder():
    cfg = small_cfg(encoder_strides="2,2,1,1", image_size=32)  # 32 -> 15 -> 7 -> 5 -> 3
    agent = DrQV2Agent((9, 32, 32), 1, cfg)
    assert agent.encoder.feature_map == (cfg.encoder_channels, 3, 3)
    agent.update(fixed_batch(size=32), 0)


@pytest.mark.parametrize("padding", [0, 1])
def test_folded_input_scaling_is_exact(padding):
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(9, 4, 3, stride=2, padding=padding)
    x = torch.randint(0, 256, (2, 9, 11, 11), dtype=torch.uint8)
    expected = conv(to_unit_range(x))
    torch.testing.assert_close(scaled_first_conv(conv, x), expected, rtol=1e-5, atol=1e-5)
    floats = x.float()
    scaled_first_conv(conv, floats)
    assert torch.equal(floats, x.float())  # the caller's tensor is not shifted in place


def test_random_shift_equals_pad_and_crop():
    x = torch.randint(0, 256, (5, 3, 10, 10), dtype=torch.uint8)
    g = torch.Generator().manual_seed(1)
    out = random_shift(x, 2, g)
    assert out.dtype == torch.uint8 and out.shape == x.shape
    shifts = torch.randint(-2, 3, (5, 2), generator=torch.Generator().manual_seed(1))
    padded = F.pad(x.float(), (2, 2, 2, 2), mode="replicate")
    for i, (dy, dx) in enumerate(shifts.tolist()):
        crop = padded[i, :, 2 + dy:2 + dy + 10, 2 + dx:2 + dx + 10]
        assert torch.equal(out[i].float(), crop)
    assert torch.equal(random_shift(x, 0), x)


def test_sample_clipped_bounds_and_gradient():
    mean = torch.full((1000, 2), 0.95, requires_grad=True)
    a = sample_clipped(mean, std=1.0, clip=0.3, generator=torch.Generator().manual_seed(0))
    assert a.max() <= 1.0 and a.min() >= 0.95 - 0.3 - 1e-6
    a.sum().backward()
    assert torch.all(mean.grad == 1.0)  # straight-through clamp keeps the gradient


def test_schedule():
    s = parse_schedule("linear(1.0,0.1,100)")
    assert s(0) == 1.0 and s(50) == pytest.approx(0.55) and s(1000) == pytest.approx(0.1)
    assert parse_schedule("0.2")(10**6) == 0.2
    with pytest.raises(ValueError, match="cannot parse"):
        parse_schedule("cosine(1,2)")


def test_same_seed_same_agent():
    a, b = (DrQV2Agent((9, 32, 32), 1, small_cfg()) for _ in range(2))
    assert all(torch.equal(p, q) for p, q in zip(a.encoder.parameters(), b.encoder.parameters()))
    c = DrQV2Agent((9, 32, 32), 1, small_cfg(seed=1))
    assert not torch.equal(next(a.actor.parameters()), next(c.actor.parameters()))


def test_critic_loss_falls_on_fixed_batch():
    torch.manual_seed(0)
    cfg = small_cfg(aug_pad=0, lr=1e-3)
    agent = DrQV2Agent((9, 32, 32), 1, cfg)
    batch = fixed_batch()
    losses = [agent.update(batch, step=10_000)["train/critic_loss"].item() for _ in range(60)]
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_only_the_critic_trains_the_encoder():
    cfg = small_cfg()
    agent = DrQV2Agent((9, 32, 32), 1, cfg)
    batch = fixed_batch()
    h = agent.encoder(batch.obs)
    agent.update_actor(h.detach(), step=0)
    assert all(p.grad is None for p in agent.encoder.parameters())
    before = [p.clone() for p in agent.encoder.parameters()]
    agent.update(batch, step=0)
    assert any(not torch.equal(a, b) for a, b in zip(before, agent.encoder.parameters()))


def test_target_critic_soft_update():
    agent = DrQV2Agent((9, 32, 32), 1, small_cfg(critic_tau=0.25))
    p = next(agent.critic.parameters())
    tp = next(agent.critic_target.parameters())
    with torch.no_grad():
        p.add_(1.0)
    old = tp.clone()
    agent.soft_update_target()
    torch.testing.assert_close(tp, old + 0.25 * (p - old))


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_update_metrics_finite(precision):
    agent = DrQV2Agent((9, 32, 32), 2, small_cfg(precision=precision))
    metrics = agent.update(fixed_batch(a=2), step=0)
    assert set(metrics) == set(agent.metric_keys)
    assert all(torch.isfinite(v).all() for v in metrics.values())
    action = agent.act(np.zeros((9, 32, 32), np.uint8), step=0, eval_mode=False)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)


def test_state_dict_round_trip_continues_identically():
    cfg = small_cfg()
    a = DrQV2Agent((9, 32, 32), 1, cfg)
    a.update(fixed_batch(), 0)
    b = DrQV2Agent((9, 32, 32), 1, cfg.replace(seed=5))
    blob = io.BytesIO()
    torch.save(a.state_dict(), blob)  # through a file, as a checkpoint does (no shared tensors)
    blob.seek(0)
    b.load_state_dict(torch.load(blob, weights_only=True))
    ma, mb = a.update(fixed_batch(seed=1), 1), b.update(fixed_batch(seed=1), 1)
    for k in ma:
        torch.testing.assert_close(ma[k], mb[k])
