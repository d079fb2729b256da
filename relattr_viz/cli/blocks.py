"""Option blocks: a command takes a group of options as one dataclass parameter.

Typer reads a command's options from its signature, one parameter each, and has no way to parse
a dataclass. :func:`grouped` gives it one: a parameter of a command whose type is a dataclass (a
*block*: each field an ``Annotated`` typer option with its default) is spread into one parameter
per field, named by the field, so the field's name is the flag (``max_gap_s`` -> ``--max-gap-s``,
the rule of :func:`relattr_viz.errors.option_flag`); the command is called with the block built
from them. Shared blocks are declared once (:mod:`.options`, :mod:`.protocol_options`) and every
command that takes the options takes the block.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import typing
from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ["grouped"]

R = TypeVar("R")


def _is_block(annotation: object) -> bool:
    return isinstance(annotation, type) and dataclasses.is_dataclass(annotation)


def _spread(block: type[Any]) -> list[inspect.Parameter]:
    """One keyword parameter per field of ``block``, with the field's typer annotation and default."""
    hints = typing.get_type_hints(block, include_extras=True)
    params = []
    for f in dataclasses.fields(block):
        if f.default is dataclasses.MISSING:
            raise TypeError(f"option block {block.__name__}: field {f.name!r} needs a default")
        params.append(
            inspect.Parameter(
                f.name, inspect.Parameter.KEYWORD_ONLY, default=f.default, annotation=hints[f.name]
            )
        )
    return params


def grouped(command: Callable[..., R]) -> Callable[..., R]:
    """``command`` as typer should see it: every block parameter spread into its fields' options,
    in the order of the signature (so the help lists them where the block stands); called with
    the blocks built again. Two options of one name fail here, when the command is declared."""
    signature = inspect.signature(command, eval_str=True)
    flat: list[inspect.Parameter] = []
    blocks: dict[str, tuple[type[Any], list[str]]] = {}
    for p in signature.parameters.values():
        if _is_block(p.annotation):
            spread = _spread(p.annotation)
            blocks[p.name] = (p.annotation, [q.name for q in spread])
            flat.extend(spread)
        else:
            flat.append(p.replace(kind=inspect.Parameter.KEYWORD_ONLY))
    names = [p.name for p in flat]
    if len(set(names)) < len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise TypeError(f"command {command.__name__}: options declared twice: {', '.join(twice)}")

    @functools.wraps(command)
    def parsed(**values: Any) -> R:
        for name, (block, fields) in blocks.items():
            values[name] = block(**{f: values.pop(f) for f in fields})
        return command(**values)

    parsed.__signature__ = signature.replace(parameters=flat)  # type: ignore[attr-defined]
    parsed.__annotations__ = {p.name: p.annotation for p in flat}
    return parsed
