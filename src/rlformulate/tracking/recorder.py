"""Where one candidate's numbers go: an MLflow run (``MLflowRecorder``), or nowhere (``NullRecorder``)."""

from __future__ import annotations

from typing import Any, Mapping

from rlformulate.tracking.adapter import MLflowAdapterFactory
from rlformulate.tracking.runs import log_artifact, log_figure, log_metrics, log_params


class MLflowRecorder:
    """Records a candidate into an existing MLflow run."""

    def __init__(self, tracking_uri: str, run_id: str, timings: bool = False):
        self.tracking_uri, self.run_id, self.timings = tracking_uri, run_id, timings

    def params(self, params: Mapping[str, Any]) -> None:
        log_params(self.tracking_uri, self.run_id, params)

    def metrics(self, metrics: Mapping[str, float], step: int = 0) -> None:
        log_metrics(self.tracking_uri, self.run_id, metrics, step=step)

    def adapter(self, prefix: str, epoch_offset: int = 0, params: bool = True) -> MLflowAdapterFactory:
        """d3rlpy's logger into this run; a continued fit passes the epochs logged before and ``params=False``."""
        return MLflowAdapterFactory(self.tracking_uri, self.run_id, prefix, self.timings, epoch_offset, params)

    def artifact(self, local_path: str, artifact_path: str | None = None) -> None:
        log_artifact(self.tracking_uri, self.run_id, local_path, artifact_path)

    def figure(self, fig: Any, artifact_file: str) -> None:
        import matplotlib.pyplot as plt

        log_figure(self.tracking_uri, self.run_id, fig, artifact_file)
        plt.close(fig)


class NullRecorder:
    """Records nothing: the library used directly, without MLflow."""

    def params(self, params) -> None: ...

    def metrics(self, metrics, step: int = 0) -> None: ...

    def adapter(self, prefix: str, epoch_offset: int = 0, params: bool = True):
        import d3rlpy

        return d3rlpy.logging.NoopAdapterFactory()

    def artifact(self, local_path: str, artifact_path: str | None = None) -> None: ...

    def figure(self, fig, artifact_file: str) -> None: ...
