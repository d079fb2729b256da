"""ROS 2 message definitions (the ``ros2msg`` schema text of an MCAP channel) parsed into fields, and
the check that a file's definition of a type is the one the project writes.

A bag carries its own definitions, and a crafted one can keep a type's name and change its fields
(``string class_id``, a PoseStamped without ``pose``, an array of 2**32 elements that makes a
decoder loop over bytes that are not there). The reader therefore accepts a channel only when its
definition has exactly the fields, types and array sizes of the project's own definition of that
type (:mod:`.msgdefs`), every nested type included; comments, constants and default values may
differ. The messages are then decoded with the project's definition (:mod:`.cdr_reader`), never
with the file's.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from relattr_viz.errors import McapFormatError, printable, shown
from relattr_viz.limits import MAX_MESSAGE_DEFINITION_BYTES

__all__ = [
    "PRIMITIVE_SIZES",
    "SEQUENCE",
    "Definitions",
    "FieldDef",
    "check_definition",
    "parse_definitions",
    "short_name",
]

#: primitive -> its size in CDR (a string: its 4-byte length, at the least)
PRIMITIVE_SIZES: dict[str, int] = {
    "bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2,
    "int32": 4, "uint32": 4, "float32": 4, "int64": 8, "uint64": 8, "float64": 8,
    "string": 4, "wstring": 4,
}  # fmt: skip

#: ``FieldDef.array`` of a sequence (``T[]``, or ``T[<=n]`` with ``bound``)
SEQUENCE = -1

#: builtin_interfaces/Time and Duration, which a definition may use without including them
_IMPLICIT = {"builtin_interfaces/Time", "builtin_interfaces/Duration"}
_TYPE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*(?:/[A-Za-z][A-Za-z0-9_]*){0,2})(<=\d+)?(?:\[(<=)?(\d*)\])?$")
_SEPARATOR = re.compile(r"^={3,}\s*$", re.MULTILINE)
_MSG_LINE = re.compile(r"^MSG:\s+(\S+)\s*$", re.MULTILINE)


@dataclass(frozen=True)
class FieldDef:
    """One field: ``type`` a primitive or ``pkg/Name``; ``array`` None for one value, ``n >= 0``
    for a fixed array of ``n``, :data:`SEQUENCE` for a sequence (``bound`` its ``<=n``, if any)."""

    name: str
    type: str
    array: int | None = None
    bound: int | None = None
    string_bound: int | None = None

    @property
    def spec(self) -> str:
        """The field's type as a definition spells it (``float64[9]``, ``int32[]``)."""
        text = self.type + (f"<={self.string_bound}" if self.string_bound is not None else "")
        if self.array is None:
            return text
        if self.array == SEQUENCE:
            return f"{text}[{'' if self.bound is None else f'<={self.bound}'}]"
        return f"{text}[{self.array}]"


#: type (``pkg/Name``) -> its fields, in order
Definitions = dict[str, tuple[FieldDef, ...]]


def short_name(msgtype: str) -> str:
    """``pkg/msg/Name`` as ``pkg/Name`` (the form nested types are named by)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) == 3 and parts[1] == "msg" else msgtype


def _shown(text: str, limit: int = 60) -> str:
    text = printable(shown(text))
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _field(line: str, package: str) -> FieldDef | None:
    """The field a definition's line declares; None for a constant; ValueError when it is not ROS."""
    parts = line.split(None, 2)
    if len(parts) < 2:
        raise ValueError(f"the line {_shown(line)!r} is not 'TYPE NAME'")
    type_text, name = parts[0], parts[1].split("#", 1)[0]
    if "=" in name or (len(parts) > 2 and parts[2].startswith("=")):
        return None  # a constant: not on the wire
    m = _TYPE.match(type_text)
    if m is None:
        raise ValueError(f"{_shown(type_text)!r} is not a ROS type")
    base, string_bound, bounded, size = m.groups()
    if base not in PRIMITIVE_SIZES:
        pieces = base.split("/")
        base = f"{package}/{pieces[0]}" if len(pieces) == 1 else f"{pieces[0]}/{pieces[-1]}"
    array: int | None = None
    bound: int | None = None
    if m.group(0).endswith("]"):
        if bounded or not size:
            array, bound = SEQUENCE, int(size) if bounded and size else None
        else:
            array = int(size)
    sb = int(string_bound[2:]) if string_bound else None
    return FieldDef(name=name, type=base, array=array, bound=bound, string_bound=sb)


def parse_definitions(msgtype: str, text: str) -> Definitions:
    """Every type a ``ros2msg`` schema defines: the first section is ``msgtype``, each later one
    the type its ``MSG: pkg/Name`` line names. ValueError when it is not a ROS definition."""
    out: Definitions = {}
    current = short_name(msgtype)
    for k, section in enumerate(_SEPARATOR.split(text)):
        m = _MSG_LINE.search(section)
        if m is not None:
            current = short_name(m.group(1))
            section = section[: m.start()] + section[m.end() :]
        elif k > 0 and section.strip():
            raise ValueError(f"a section after the first has no 'MSG: pkg/Name' line (section {k + 1})")
        package = current.split("/")[0]
        fields = []
        for raw in section.splitlines():
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            f = _field(line, package)
            if f is not None:
                fields.append(f)
        if current in out:
            raise ValueError(f"{_shown(current)} is defined twice")
        out[current] = tuple(fields)
    return out


def _differs(expected: Definitions, found: Definitions, exp_type: str, prefix: str) -> str | None:
    """How ``found``'s definition of ``exp_type`` differs from ``expected``'s (None: it does not).
    The walk follows the expected types, so a recursive or deep crafted definition ends it."""
    fields = found.get(exp_type)
    if fields is None:
        if exp_type in _IMPLICIT:
            fields = expected[exp_type]
        else:
            return f"it uses {exp_type} without defining it"
    want = expected[exp_type]
    for k, w in enumerate(want):
        if k >= len(fields):
            return f"it lacks the field {prefix}{w.name} ({w.spec})"
        f = fields[k]
        if f.name != w.name or f.spec != w.spec:
            return (
                f"it declares {_shown(f.spec)} {_shown(prefix + f.name)} where relattr-viz reads "
                f"{w.spec} {prefix}{w.name}"
            )
        if w.type not in PRIMITIVE_SIZES:
            why = _differs(expected, found, w.type, f"{prefix}{w.name}.")
            if why is not None:
                return why
    if len(fields) > len(want):
        extra = fields[len(want)]
        name, spec = _shown(prefix + extra.name), _shown(extra.spec)
        return f"it has a field {name} ({spec}) that relattr-viz does not write"
    return None


def check_definition(topic: str, msgtype: str, text: bytes, expected: Definitions, path: Path) -> None:
    """McapFormatError naming ``path``, ``topic`` and the first field that differs when the file's
    definition of ``msgtype`` (the schema data ``text``) is not ``expected``."""
    where = f"channel {topic}: its {msgtype} definition"
    if len(text) > MAX_MESSAGE_DEFINITION_BYTES:
        raise McapFormatError(
            f"{where} is {len(text):,} bytes, more than the {MAX_MESSAGE_DEFINITION_BYTES:,} a "
            "ROS 2 definition of its fields needs",
            path,
        )
    try:
        found = parse_definitions(msgtype, text.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise McapFormatError(f"{where} is unreadable ({exc})", path) from exc
    why = _differs(expected, found, short_name(msgtype), "")
    if why is not None:
        raise McapFormatError(f"{where} is not the one relattr-viz writes: {why}", path)
