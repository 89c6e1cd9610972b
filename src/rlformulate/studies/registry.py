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


def kinds() -> list[StudyKind]:
    """Every registered kind, in registration order."""
    return list(_KINDS.values())
