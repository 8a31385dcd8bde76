"""The benchmarks' torch thread count: one, the training script's default (--torch-threads)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

#: Torch threads for every benchmark that runs torch (the VMAS anchor, the TorchRL collector).
TORCH_THREADS = 1


@contextlib.contextmanager
def torch_threads(threads: int = TORCH_THREADS) -> Iterator[None]:
    """Run the block with torch on ``threads`` threads, then restore the count it had."""
    import torch

    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads must be an int >= 1, got {threads!r}")
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)
