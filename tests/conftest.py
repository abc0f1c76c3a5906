import os

import pytest

# The tests use tiny networks: one thread each is fastest, and passive OpenMP waiting keeps
# a test from stalling when another process (a background run, a subprocess) holds the cores.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


@pytest.fixture
def tiny_frames():
    """Deterministic synthetic frames: the value encodes the absolute step index."""

    def make(index: int, size: int = 8):
        import numpy as np

        return np.full((3, size, size), index % 251, dtype=np.uint8)

    return make
