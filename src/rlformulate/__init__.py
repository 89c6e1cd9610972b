"""rlformulate: formulate RL problems (state space, reward) from logged data via OPE.

What a user imports (each name loads its module on first use, so ``import rlformulate.envs``
stays light):

- configs: ``load_config(path, overrides)`` reads a study config of any kind, ``parse_config(dict)``
  validates a mapping, ``validate_config(cfg)`` checks it against its dataset; errors are ``ConfigError``;
- running: ``run_study(cfg_or_path, output_dir)`` runs the study's Prefect flow and returns its
  ``result.json`` as a dict; ``render(result)`` prints its table;
- estimators: ``get_estimator(name)``, ``estimator_names()``, ``bootstrap_mean``, ``fit_cql``, ``fit_fqe``;
- environments: ``envs`` (``import rlformulate.envs`` registers ``rlformulate/MATB-v0``), ``make_lunarlander``,
  ``make_matb``;
- study kinds: ``StudyKind`` and ``register_kind`` to add one.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from rlformulate.version import __version__

_EXPORTS = {  # public name -> (module, attribute)
    "ConfigError": ("rlformulate.config.load", "ConfigError"),
    "load_config": ("rlformulate.studies", "load_config"),
    "parse_config": ("rlformulate.studies", "parse_config"),
    "validate_config": ("rlformulate.studies", "validate"),
    "render": ("rlformulate.studies", "render"),
    "run_study": ("rlformulate.flows.run", "run_study"),
    "get_estimator": ("rlformulate.ope.estimators", "get_estimator"),
    "estimator_names": ("rlformulate.ope.estimators", "estimator_names"),
    "bootstrap_mean": ("rlformulate.ope.bootstrap", "bootstrap_mean"),
    "fit_cql": ("rlformulate.training.cql", "fit_cql"),
    "fit_fqe": ("rlformulate.ope.fqe.fit", "fit_fqe"),
    "make_lunarlander": ("rlformulate.envs.lunarlander", "make_env"),
    "make_matb": ("rlformulate.envs.matb", "make_env"),
    "StudyKind": ("rlformulate.studies.registry", "StudyKind"),
    "register_kind": ("rlformulate.studies.registry", "register"),
}

__all__ = [
    "ConfigError", "StudyKind", "__version__", "bootstrap_mean", "envs", "estimator_names", "fit_cql", "fit_fqe",
    "get_estimator", "load_config", "make_lunarlander", "make_matb", "parse_config", "register_kind", "render",
    "run_study", "validate_config",
]

if TYPE_CHECKING:  # for type checkers and IDEs; at run time the names load lazily
    from rlformulate import envs
    from rlformulate.config.load import ConfigError
    from rlformulate.envs.lunarlander import make_env as make_lunarlander
    from rlformulate.envs.matb import make_env as make_matb
    from rlformulate.flows.run import run_study
    from rlformulate.ope.bootstrap import bootstrap_mean
    from rlformulate.ope.estimators import estimator_names, get_estimator
    from rlformulate.ope.fqe.fit import fit_fqe
    from rlformulate.studies import load_config, parse_config, render
    from rlformulate.studies import validate as validate_config
    from rlformulate.studies.registry import StudyKind
    from rlformulate.studies.registry import register as register_kind
    from rlformulate.training.cql import fit_cql


def __getattr__(name: str):
    if name == "envs":
        return importlib.import_module("rlformulate.envs")
    if name not in _EXPORTS:
        raise AttributeError(f"module 'rlformulate' has no attribute {name!r}")
    module, attr = _EXPORTS[name]
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
