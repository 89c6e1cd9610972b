"""How a candidate task sets up the worker process it runs in, whatever runs it (a process pool, threads, Dask)."""

from __future__ import annotations

import logging

from rlformulate.config.sections import StudyBase
from rlformulate.training.epochs import quiet_d3rlpy_logs


def setup_worker(config: StudyBase) -> None:
    """torch's threads per worker process (``runtime.torch_threads``); our epoch and result lines at INFO, so they
    reach Prefect's handlers; d3rlpy's own per-epoch lines silenced."""
    import torch

    torch.set_num_threads(config.runtime.torch_threads)
    logging.getLogger("rlformulate").setLevel(logging.INFO)
    quiet_d3rlpy_logs()
