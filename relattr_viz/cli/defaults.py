"""Option defaults read from the options dataclasses, so that each default is written once."""

from __future__ import annotations

import dataclasses
from typing import Any

__all__ = ["default"]


def default(cls: type[Any], name: str) -> Any:
    """The default of field ``name`` of dataclass ``cls`` (its factory's value where it has one).

    A name that is not a field with a default fails at import, so that a renamed field cannot
    leave the CLI with a stale literal.
    """
    for f in dataclasses.fields(cls):
        if f.name != name:
            continue
        if f.default is not dataclasses.MISSING:
            return f.default
        if f.default_factory is not dataclasses.MISSING:
            return f.default_factory()
        break
    raise TypeError(f"{cls.__name__} has no field {name!r} with a default")
