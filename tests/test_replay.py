import numpy as np
import pytest
import torch

from patchail.data import ReplayBuffer
from replay_reference import ReferenceReplay


def fill(buffers, episodes, rng, size=8, action_dim=2):
    """Write the same synthetic episodes into every buffer. ``episodes``: list of (length, terminal)."""
    index = 0
    for length, terminal_end in episodes:
        frame = np.full((3, size, size), index % 251, np.uint8)
        for b in buffers:
            b.add_first(frame if isinstance(b, ReferenceReplay) else np.concatenate([frame] * 3))
        index += 1
        for t in range(length):
            frame = np.full((3, size, size), index % 251, np.uint8)
            frame[0, 0, 0] = t % 256  # make frames of different steps distinguishable
            action = rng.uniform(-1, 1, action_dim).astype(np.float32)
            reward = float(rng.uniform(0, 1))
            term = terminal_end and t == length - 1
            for b in buffers:
                if isinstance(b, ReferenceReplay):
                    b.add(action, reward, frame, term)
                else:
                    b.add(action, reward, np.concatenate([frame] * 3), term)
            index += 1


def compare_all(buf, ref):
    idx = np.arange(buf.oldest, buf._added)
    valid = buf._valid(idx)
    ref_valid = np.array([ref.valid(int(i)) for i in idx])
    np.testing.assert_array_equal(valid, ref_valid)
    idx = idx[valid]
    assert len(idx) > 0
    batch = buf.gather(idx, next_obs_1=True, pairs=True)
    assert batch.obs_seq.shape == (len(idx), buf.nstep + 1, *batch.obs.shape[1:])
    for row, i in enumerate(idx):
        i = int(i)
        reward, disc, last = ref.target(i)
        # the one-step pairs inside the n-step return: stacks i+j (capped at the bootstrap step)
        for j in range(buf.nstep + 1):
            np.testing.assert_array_equal(batch.obs_seq[row, j].numpy(), ref.stack(min(i + j, last))[0])
        weights = [buf.gamma ** j if i + j < last else 0.0 for j in range(buf.nstep)]
        np.testing.assert_allclose(batch.pair_weight[row].numpy(), weights, rtol=1e-6)
        # per-pair rewards weighted this way rebuild the n-step reward (what relabelling relies on)
        per_pair = [ref.steps[min(i + j + 1, len(ref.steps) - 1)]["reward"] for j in range(buf.nstep)]
        assert float(np.dot(weights, per_pair)) == pytest.approx(reward, rel=1e-5, abs=1e-6)
        np.testing.assert_array_equal(batch.obs[row].numpy(), ref.stack(i)[0])
        np.testing.assert_array_equal(batch.next_obs[row].numpy(), ref.stack(last)[0])
        np.testing.assert_array_equal(batch.next_obs_1[row].numpy(), ref.stack(i + 1)[0])
        np.testing.assert_array_equal(batch.action[row].numpy(), ref.steps[i + 1]["action"])
        assert batch.reward[row].item() == pytest.approx(reward, rel=1e-5, abs=1e-6)
        assert batch.discount[row].item() == pytest.approx(disc, rel=1e-6)


@pytest.mark.parametrize("nstep,frame_stack", [(3, 3), (1, 1), (5, 2)])
def test_matches_reference_without_wrap(nstep, frame_stack):
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(10_000, (3, 8, 8), 2, frame_stack=frame_stack, nstep=nstep, gamma=0.9)
    ref = ReferenceReplay(10_000, frame_stack, nstep, 0.9)
    # truncated episodes, terminal ones, one shorter than n, and a running episode at the end
    fill([buf, ref], [(7, False), (4, True), (2, True), (1, False), (9, False)], rng)
    compare_all(buf, ref)


def test_matches_reference_after_wraparound():
    rng = np.random.default_rng(1)
    buf = ReplayBuffer(23, (3, 8, 8), 2, frame_stack=3, nstep=3, gamma=0.99)
    ref = ReferenceReplay(23, 3, 3, 0.99)
    fill([buf, ref], [(6, False), (5, True), (8, False), (7, True), (6, False), (3, False)], rng)
    assert buf._added > buf.capacity
    compare_all(buf, ref)


def test_first_frame_repeats_like_reset():
    buf = ReplayBuffer(100, (3, 4, 4), 1, frame_stack=3, nstep=3)
    first = np.full((9, 4, 4), 7, np.uint8)
    buf.add_first(first)
    buf.add(np.zeros(1), 1.0, np.full((9, 4, 4), 9, np.uint8), False)
    batch = buf.gather(np.array([0]))
    np.testing.assert_array_equal(batch.obs[0].numpy(), first)
    # next obs at step 1 = [first, first, new]: the stack never reaches into the previous episode
    assert batch.next_obs[0, :6].eq(7).all() and batch.next_obs[0, 6:].eq(9).all()


def test_truncation_bootstraps_and_terminal_does_not():
    buf = ReplayBuffer(100, (3, 4, 4), 1, frame_stack=1, nstep=3, gamma=0.5)
    obs = np.zeros((3, 4, 4), np.uint8)
    buf.add_first(obs)
    buf.add(np.zeros(1), 1.0, obs, False)
    buf.add(np.zeros(1), 2.0, obs, False)  # truncated here (time limit): no terminal flag
    buf.add_first(obs)
    buf.add(np.zeros(1), 4.0, obs, True)  # terminal
    r, d, _ = buf.nstep_targets(np.array([0, 3]))
    assert r.tolist() == [1.0 + 0.5 * 2.0, 4.0]
    assert d.tolist() == [0.25, 0.0]


def test_sampling_only_valid_and_uniform_shape():
    rng = np.random.default_rng(2)
    buf = ReplayBuffer(50, (3, 8, 8), 2, frame_stack=3, nstep=3, seed=3)
    fill([buf], [(10, False)] * 8, rng)
    idx = buf.sample_indices(2000)
    assert buf._valid(idx).all()
    batch = buf.sample(32, next_obs_1=True)
    assert batch.obs.shape == (32, 9, 8, 8) and batch.obs.dtype == torch.uint8
    assert batch.next_obs.shape == batch.next_obs_1.shape == (32, 9, 8, 8)
    assert batch.reward.shape == batch.discount.shape == (32,)
    assert batch.action.shape == (32, 2)


def test_empty_buffer_errors_clearly():
    buf = ReplayBuffer(50, (3, 8, 8), 2)
    with pytest.raises(RuntimeError, match="no complete transition"):
        buf.sample(4)
    with pytest.raises(RuntimeError, match="add_first"):
        buf.add(np.zeros(2), 0.0, np.zeros((9, 8, 8), np.uint8), False)


def test_memory_per_transition_at_84():
    buf = ReplayBuffer(1000, (3, 84, 84), 12)  # quadruped has the largest action (12)
    assert buf.bytes_per_transition() <= 21.5 * 1024
    assert buf.bytes_per_transition() >= 3 * 84 * 84  # the frame itself is stored


def test_state_dict_round_trip():
    rng = np.random.default_rng(4)
    a = ReplayBuffer(40, (3, 8, 8), 2, seed=5)
    fill([a], [(9, False), (12, True), (30, False)], rng)
    b = ReplayBuffer(40, (3, 8, 8), 2, seed=99)
    b.load_state_dict(a.state_dict())
    ia, ib = a.sample_indices(64), b.sample_indices(64)
    np.testing.assert_array_equal(ia, ib)  # the sampler's RNG state travels too
    for k, v in a.gather(ia)._asdict().items():
        if v is not None:
            assert torch.equal(v, getattr(b.gather(ib), k)), k


# ---------------------------------------------------------------------- chunks and files
@pytest.mark.parametrize("chunk_steps", [1, 7, 23])
@pytest.mark.parametrize("on_disk", [False, True])
def test_chunks_and_files_match_the_reference_across_wraparound(tmp_path, chunk_steps, on_disk):
    rng = np.random.default_rng(1)
    storage = tmp_path / "replay" if on_disk else None
    buf = ReplayBuffer(23, (3, 8, 8), 2, frame_stack=3, nstep=3, gamma=0.99, storage=storage, chunk_steps=chunk_steps)
    ref = ReferenceReplay(23, 3, 3, 0.99)
    fill([buf, ref], [(6, False), (5, True), (8, False), (7, True), (6, False), (3, False)], rng)
    assert buf._added > buf.capacity
    compare_all(buf, ref)
    # memory follows what is stored: chunks wholly older than the window were freed
    assert all((c + 1) * chunk_steps > buf.oldest for c in buf._fields["frames"].chunks)


def test_a_buffer_allocates_as_it_fills():
    buf = ReplayBuffer(1_000_000, (3, 84, 84), 6)
    assert buf.chunk_steps * 3 * 84 * 84 <= 64 * 2**20 and not buf._fields["frames"].chunks
    buf.add_first(np.zeros((9, 84, 84), np.uint8))
    assert len(buf._fields["frames"].chunks) == 1  # one chunk, not the whole capacity


def test_on_disk_state_is_small_and_resume_drops_later_steps(tmp_path):
    rng = np.random.default_rng(6)
    storage = tmp_path / "replay"
    a = ReplayBuffer(40, (3, 8, 8), 2, seed=5, storage=storage, chunk_steps=8)
    fill([a], [(9, False), (12, True), (30, False)], rng)
    a.flush()
    state = a.state_dict()
    assert not any(isinstance(v, torch.Tensor) for v in state.values())  # no step data in the checkpoint
    a.committed()
    names = {p.name for p in storage.iterdir()}
    assert not any(p.startswith("frames_") and int(p[7:15]) < a.oldest // 8 for p in names)  # old chunks gone
    held = np.arange(a.oldest, a._added - 1)
    held = held[a._valid(held)]
    expected = a.gather(held)
    fill([a], [(20, False)], rng)  # steps after the checkpoint, then a crash
    b = ReplayBuffer(40, (3, 8, 8), 2, seed=99, storage=storage, chunk_steps=8)
    b.load_state_dict(state)
    assert b._added == state["added"]
    got = b.gather(held)
    for k, v in expected._asdict().items():  # every field, n-step targets included: no later step leaks in
        if v is not None:
            assert torch.equal(v, getattr(got, k)), k
    # new steps overwrite the dropped ones
    b.add_first(np.full((9, 8, 8), 201, np.uint8))
    assert (b.frames(np.array([state["added"]])) == 201).all()
    assert max(int(p.name[-12:-4]) for p in storage.glob("frames_*.npy")) == (state["added"] - 1) // 8


def test_missing_replay_files_are_one_clear_error(tmp_path):
    rng = np.random.default_rng(7)
    a = ReplayBuffer(40, (3, 8, 8), 2, storage=tmp_path / "r", chunk_steps=8)
    fill([a], [(20, False)], rng)
    state = a.state_dict()
    (tmp_path / "r" / "frames_00000001.npy").unlink()
    from patchail.data.replay import ReplayStorageError

    with pytest.raises(ReplayStorageError, match="frames_00000001.npy: replay file missing"):
        ReplayBuffer(40, (3, 8, 8), 2, storage=tmp_path / "r", chunk_steps=8).load_state_dict(state)


def test_an_old_in_checkpoint_replay_loads_into_files(tmp_path):
    rng = np.random.default_rng(8)
    mem = ReplayBuffer(23, (3, 8, 8), 2, chunk_steps=5)
    fill([mem], [(15, False), (20, False)], rng)
    disk = ReplayBuffer(23, (3, 8, 8), 2, storage=tmp_path / "r", chunk_steps=5)
    disk.load_state_dict(mem.state_dict())
    idx = np.arange(mem.oldest, mem._added - 1)
    idx = idx[mem._valid(idx)]
    for k, v in mem.gather(idx)._asdict().items():
        if v is not None:
            assert torch.equal(v, getattr(disk.gather(idx), k)), k


def test_a_full_disk_is_one_clear_error(tmp_path, monkeypatch):
    import errno
    import os

    from patchail.data.replay import ReplayStorageError

    def full(fd, offset, length):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "posix_fallocate", full)
    buf = ReplayBuffer(40, (3, 8, 8), 2, storage=tmp_path / "r", chunk_steps=8)
    with pytest.raises(ReplayStorageError, match="cannot reserve .* bytes for replay steps"):
        buf.add_first(np.zeros((9, 8, 8), np.uint8))
