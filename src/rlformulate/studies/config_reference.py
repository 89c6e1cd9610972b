"""Print the config reference (markdown) from the pydantic models: ``python -m rlformulate.studies.config_reference``.

Its output is the body of the docs page ``docs/reference/config.md``; ``tests/config/test_config.py`` checks the page is current.
"""

from __future__ import annotations

import typing

from pydantic import BaseModel

from rlformulate.config.sections import StudyBase
from rlformulate.studies.registry import kinds


def _models_in(annotation) -> list[type[BaseModel]]:
    args = typing.get_args(annotation) or (annotation,)
    found = []
    for a in args:
        if isinstance(a, type) and issubclass(a, BaseModel):
            found.append(a)
        else:
            found += [m for m in _models_in(a) if m not in found] if typing.get_args(a) else []
    return found


def rows(model: type[BaseModel], prefix: str = "") -> list[tuple[str, str, str]]:
    out = []
    for name, f in model.model_fields.items():
        key = f"{prefix}{f.alias or name}"
        nested = _models_in(f.annotation)
        default = "required" if f.is_required() else repr(f.get_default(call_default_factory=True))
        if nested and not f.is_required() and isinstance(f.get_default(call_default_factory=True), BaseModel):
            default = "(section)"
        out.append((key, default if len(default) < 40 else "(see configs)", (f.description or "").replace("|", "/")))
        for sub in nested:
            origin = typing.get_origin(f.annotation)
            out += rows(sub, key + {list: "[].", dict: ".<name>."}.get(origin, "."))
    return out


def _table(keyed_rows: list[tuple[str, str, str]]) -> list[str]:
    return ["| key | default | meaning |", "|---|---|---|"] + [f"| `{k}` | `{d}` | {m} |" for k, d, m in keyed_rows]


def markdown() -> str:
    """The sections every kind shares, then one subsection per study kind with its own keys."""
    shared = rows(StudyBase)
    common = {k for k, _, _ in shared}
    lines = ["## Every study kind", ""] + _table(shared)
    for kind in kinds():
        own = [r for r in rows(kind.config) if r[0] not in common]
        lines += ["", f"## `kind: {kind.name}`", ""] + _table(own)
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown())
