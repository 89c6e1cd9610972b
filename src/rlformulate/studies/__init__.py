"""Study kinds, one package each, and what dispatches on a config's ``kind``.

Importing this package registers every shipped kind (``registry``). :func:`load_config` reads a
YAML config of any kind, :func:`parse_config` validates a stored one (a parent run's
``config.json``), and :func:`render` prints a ``result.json`` with its kind's table.
"""

from __future__ import annotations

import sys
from pathlib import Path

from rich.console import Console

from rlformulate.config.load import ConfigError, read_config, validate_model
from rlformulate.studies.registry import StudyKind, get, known_kinds

# isort: off
# Each package registers its kind. The order of registration is the order of the config reference (docs/reference/config.md).
from rlformulate.studies import state_space, reward, ope_quality, online_eval  # noqa: E402, F401
# isort: on


def kind_of(data: dict, source: str) -> StudyKind:
    """The registered kind a config mapping declares; ConfigError when it declares none we know."""
    name = data.get("kind")
    if name not in known_kinds():
        got = "missing" if name is None else f"{name!r} is not a study kind"
        raise ConfigError(f"{source}: invalid config: kind: {got}; expected one of {known_kinds()}.")
    return get(name)


def parse_config(data: dict, source: str = "config"):
    """Validate an already loaded config mapping (e.g. a stored ``config.json``) with its kind's model."""
    return validate_model(kind_of(data, source).config, data, source)


def load_config(path: str | Path, overrides: list[str] | None = None):
    """Read, override and validate a study config of any kind. Raises ConfigError with a readable message."""
    return parse_config(read_config(path, overrides), str(path))


def validate(cfg) -> str:
    """Check a config and its dataset without training (ConfigError / DatasetError); a one-line summary."""
    return get(cfg.kind).validate(cfg)


def render(result: dict, console: Console | None = None) -> None:
    """Print a ``result.json`` with its kind's table."""
    # a pipe or a CI log gets a wide table instead of rich's 80 columns
    console = console or Console(width=None if sys.stdout.isatty() else 140)
    get(result["kind"]).render(result, console)
