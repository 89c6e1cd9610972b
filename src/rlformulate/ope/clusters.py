"""The unit that OPE's intervals resample: episodes, or clusters of episodes (``ope.bootstrap.cluster``).

Logged episodes from a few people are not independent draws from the people a policy will meet: a
participant's sessions share their skill and their physiology. Resampling episodes then measures the
error of the value *for these people*. Resampling participants, with all their episodes (the cluster
bootstrap), measures it for new ones, which is what a study's ground truth rolls out.
"""

from __future__ import annotations

import numpy as np

from rlformulate.config.load import ConfigError
from rlformulate.ope.bootstrap import cluster_means

FIELD = "ope.bootstrap.cluster"


def row_clusters(dataset, column: str | None) -> np.ndarray | None:
    """Each logged row's cluster label (N,), or None when ``column`` is None. Raises ConfigError naming the field."""
    if column is None:
        return None
    frame = dataset.frame
    if column not in frame.columns:
        raise ConfigError(f"{FIELD}: the logged table has no column {column!r}; its columns are "
                          f"{', '.join(map(str, frame.columns))}")
    labels = frame[column]
    missing = np.flatnonzero(labels.isna().to_numpy())
    if missing.size:
        raise ConfigError(f"{FIELD}: column {column!r} is empty at row {int(missing[0])}; every row needs its cluster")
    spans = labels.groupby(frame[dataset.schema.episode].to_numpy(), sort=False).nunique()
    split = spans[spans > 1]
    if len(split):
        raise ConfigError(f"{FIELD}: episode {split.index[0]} has {int(split.iloc[0])} values of {column!r}; "
                          "a cluster must hold whole episodes")
    if labels.nunique() < 2:
        raise ConfigError(f"{FIELD}: column {column!r} has a single value; a cluster bootstrap needs at least 2 "
                          "clusters")
    return labels.to_numpy()


def check_cluster(dataset_cfg, column: str | None) -> None:
    """``ope.bootstrap.cluster`` against a user's file now, before anything is written (ConfigError).

    A collected dataset does not exist yet; the study checks it once it is collected (``row_clusters``).
    """
    if column is not None and dataset_cfg.source in ("file", "minari"):
        from rlformulate.data.sources import open_dataset

        row_clusters(open_dataset(dataset_cfg, dataset_cfg.path), column)


def resampled_units(fits: np.ndarray, dataset, clusters: np.ndarray | None) -> np.ndarray:
    """(K, n0) V(s0) of K fits -> the units the intervals and P(best) resample.

    The initial states themselves (unchanged) without clusters; with them, each cluster's mean over its
    initial states, (K, G) (``rlformulate.ope.bootstrap.cluster_means``).
    """
    if clusters is None:
        return fits
    return cluster_means(fits, clusters[dataset.initial_rows()])
