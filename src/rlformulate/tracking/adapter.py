"""A d3rlpy ``LoggerAdapter`` that writes per-epoch training metrics to an MLflow run."""

from __future__ import annotations

import time
from typing import Any

from mlflow.entities import Metric, Param

from rlformulate.tracking.runs import _client, _log_batch, flatten_params


class MLflowAdapter:
    """d3rlpy ``LoggerAdapter`` that writes to one existing MLflow run.

    Metrics become ``{prefix}.{name}`` with ``step=epoch`` (d3rlpy counts epochs
    from 1, plus ``epoch_offset``: the epochs an earlier fit of the same model logged); params become
    ``{prefix}.{key}`` (not with ``params=False``: a continued fit, whose params its first fit logged). Nothing is written to disk. d3rlpy's timing
    metrics (``time_sample_batch``, ``time_algorithm_update``, ...) are dropped unless
    ``timings``: they would drown the losses in MLflow's compare view.
    """

    def __init__(self, tracking_uri: str, run_id: str, prefix: str, timings: bool = False, epoch_offset: int = 0,
                 params: bool = True):
        self._client = _client(tracking_uri)
        self._run_id = run_id
        self._prefix = prefix
        self._timings = timings
        self._offset, self._params = epoch_offset, params
        self._pending: list[Metric] = []

    def write_params(self, params: dict[str, Any]) -> None:
        if not self._params:
            return
        flat = flatten_params(params, self._prefix)
        _log_batch(self._client, self._run_id, "params", [Param(k, v) for k, v in flat.items()])

    def before_write_metric(self, epoch: int, step: int) -> None:
        self._pending = []

    def write_metric(self, epoch: int, step: int, name: str, value: float) -> None:
        if name.startswith("time_") and not self._timings:
            return
        key = f"{self._prefix}.{name}"
        self._pending.append(Metric(key, float(value), int(time.time() * 1000), int(epoch) + self._offset))

    def after_write_metric(self, epoch: int, step: int) -> None:
        _log_batch(self._client, self._run_id, "metrics", self._pending)
        self._pending = []

    def save_model(self, epoch: int, algo: Any) -> None: ...

    def watch_model(self, epoch: int, step: int) -> None: ...

    def close(self) -> None: ...


class MLflowAdapterFactory:
    """d3rlpy LoggerAdapterFactory: ``algo.fit(..., logger_adapter=MLflowAdapterFactory(...))``."""

    def __init__(self, tracking_uri: str, run_id: str, prefix: str, timings: bool = False, epoch_offset: int = 0,
                 params: bool = True):
        self.tracking_uri = tracking_uri
        self.run_id = run_id
        self.prefix = prefix
        self.timings = timings
        self.epoch_offset, self.params = epoch_offset, params

    def create(self, algo: Any, experiment_name: str, n_steps_per_epoch: int) -> MLflowAdapter:
        return MLflowAdapter(self.tracking_uri, self.run_id, self.prefix, self.timings, self.epoch_offset, self.params)
