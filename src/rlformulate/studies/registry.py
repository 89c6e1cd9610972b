"""The registry of study kinds: each kind's package registers one :class:`StudyKind`.

A kind declares, once, its name, its config model, the validator ``rlformulate validate`` runs,
the flow that runs it (``"module:function"``, so that the library never imports Prefect), and
the renderer of its ``result.json``. ``run``, ``validate``, ``report`` and ``rerun`` dispatch
through :func:`get`. Adding a kind is one package under ``rlformulate/studies/`` with one
``register(StudyKind(...))`` line, plus its import in ``rlformulate/studies/__init__.py``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

from pydantic import BaseModel

_KINDS: dict[str, StudyKind] = {}


@dataclass(frozen=True)
class StudyKind:
    name: str  # the config's ``kind``
    config: type[BaseModel]  # the pydantic model of the whole study config
    validate: Callable[[BaseModel], str]  # checks config + dataset without training; returns a summary line
    flow: str  # "module:function(config, output_dir, tracking_uri, artifact_root, parent_run_id) -> flow state"
    render: Callable[..., None]  # render(result, console) prints the ranked table of a result.json

    def runner(self) -> Callable:
        """The function that runs this kind's flow (imported on demand: it lives on the Prefect side)."""
        module, _, attr = self.flow.partition(":")
        return getattr(importlib.import_module(module), attr)


def register(kind: StudyKind) -> StudyKind:
    if kind.name in _KINDS and _KINDS[kind.name] != kind:
        raise ValueError(f"study kind {kind.name!r} is already registered")
    _KINDS[kind.name] = kind
    return kind


def known_kinds() -> list[str]:
    return sorted(_KINDS)


def get(name: str) -> StudyKind:
    """The registered kind ``name``; KeyError names the known kinds."""
    try:
        return _KINDS[name]
    except KeyError:
        raise KeyError(f"unknown study kind {name!r}; known: {known_kinds()}") from None


def lazy_exports(package: str, exports: dict[str, str]) -> Callable[[str], object]:
    """A module ``__getattr__`` (PEP 562) for a kind's package: ``name`` loads from ``package.<exports[name]>`` on first use.

    A kind registers its config model, validator and renderer on import, and nothing heavier:
    reading a config needs neither d3rlpy nor torch, which its ``evaluate`` module imports.
    """

    def __getattr__(name: str):
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{exports[name]}"), name)

    return __getattr__


def kinds() -> list[StudyKind]:
    """Every registered kind, in registration order."""
    return list(_KINDS.values())
