import pytest
import torch

from patchail.augment import (DISC_AUGMENTATIONS, disc_augment, rand_augment, random_crop_resize, random_cutout,
                              random_shift)


def batch():
    return torch.randint(0, 256, (6, 9, 20, 20), generator=torch.Generator().manual_seed(0), dtype=torch.uint8)


@pytest.mark.parametrize("kind", DISC_AUGMENTATIONS)
def test_shape_dtype_and_seeded(kind):
    x = batch()
    a = disc_augment(x, kind, torch.Generator().manual_seed(3))
    b = disc_augment(x, kind, torch.Generator().manual_seed(3))
    assert a.shape == x.shape and a.dtype == x.dtype and torch.equal(a, b)
    if kind != "none":
        assert not torch.equal(a, x)


def test_cutout_zeroes_one_square_per_sample():
    x = torch.full((4, 3, 12, 12), 7, dtype=torch.uint8)
    out = random_cutout(x, 4, torch.Generator().manual_seed(0))
    zeros = (out == 0).all(1)  # (B, H, W): the same hole in every channel
    assert zeros.flatten(1).sum(1).tolist() == [16] * 4
    assert (out[out != 0] == 7).all()


def test_identity_affines_keep_the_image():
    x = batch()
    assert torch.equal(random_crop_resize(x, min_scale=1.0, generator=torch.Generator().manual_seed(0)), x)
    assert torch.equal(rand_augment(x, magnitude=0.0, generator=torch.Generator().manual_seed(0)), x)


def test_shift_reexported_from_networks():
    from patchail.networks import random_shift as from_networks

    assert from_networks is random_shift
    with pytest.raises(ValueError, match="disc augmentation"):
        disc_augment(batch(), "mixup")
