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


@pytest.fixture
def cli_here(capsys):
    """``patchail ARGS`` run in this process: ``(exit code, stdout, stderr)``. For the error paths,
    which stop before any training: a fresh interpreter per case would spend seconds on imports.
    The real entry point (``python -m patchail.cli``) runs in the tests of real runs."""
    import torch

    from patchail.cli import main

    def run(*args):
        threads = torch.get_num_threads()
        capsys.readouterr()
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:  # argparse's usage errors
            code = exc.code
        finally:
            torch.set_num_threads(threads)
        out = capsys.readouterr()
        return code, out.out, out.err

    return run
