"""One selector grammar for every command, format and config.

A selector names one numeric field of a log::

    [BUS:]SOURCE[.FIELD.PATH][@GROUP]

- ``SOURCE`` is a topic, a CSV column (or, later, an MDF channel or a CAN message). A
  bare source is the longest name in the log that the text starts with, followed by a
  ``.`` (or ``/``, the slash form of ROS topics) or by the end. A name that itself holds
  a separator is quoted: ``"ASAM_[15].M.MATRIX"@3``; inside quotes, ``\\"`` is a quote
  and ``\\\\`` a backslash.
- ``FIELD.PATH`` follows message fields, with ``[i]`` for array entries:
  ``linear_acceleration.z``, ``orientation_covariance[0]``. After a topic, the slash
  form ``/imu/body/linear_acceleration/z`` reads the same.
- ``@GROUP`` (digits) picks one of several channel groups that share a name; ``BUS:``
  picks a CAN bus. Both are reserved for the MDF and CAN readers; the ROS, MCAP and CSV
  readers refuse them with a clear error.

A text that is exactly the name of a source (a CSV column ``accel@body``, say) selects
that source before any of this applies. Per-corner patterns will name a corner in
``{corner}``, which no ROS name or CSV header of ours may contain.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

from suspscan.errors import SuspscanError

FieldPath = tuple[str | int, ...]

_GROUP = re.compile(r"@(\d+)$")
_BUS = re.compile(r"^([A-Za-z][A-Za-z0-9_-]*):(?=[^/])")
_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")


class SelectorError(SuspscanError, ValueError):
    """A selector that does not follow the grammar."""


@dataclass(frozen=True)
class Selector:
    """A parsed selector.

    ``source`` is the quoted source name, or None when it is bare and must be resolved
    against the log's names; ``rest`` is the unquoted text after the bus and quote
    (the bare source and field path); ``group`` and ``bus`` are the qualifiers.
    """

    text: str
    rest: str
    source: str | None = None
    group: int | None = None
    bus: str | None = None


def parse_selector(text: str) -> Selector:
    """Split a selector into its parts (see the module docstring)."""
    body = text.strip()
    if not body:
        raise SelectorError("selector '': expected TOPIC.FIELD.PATH or a CSV column name")
    group = None
    if m := _GROUP.search(body):
        group, body = int(m.group(1)), body[: m.start()]
    bus = None
    if m := _BUS.match(body):
        bus, body = m.group(1), body[m.end() :]
    source = None
    if body.startswith('"'):
        name, k, escaped = [], 1, False
        while k < len(body):
            c = body[k]
            if escaped:
                name.append(c)
                escaped = False
            elif c == "\\":
                escaped = True
            elif c == '"':
                break
            else:
                name.append(c)
            k += 1
        if k >= len(body):
            raise SelectorError(f'selector {text!r}: unterminated quote; close the name with "')
        source, body = "".join(name), body[k + 1 :]
        if body and body[0] not in "./":
            raise SelectorError(f"selector {text!r}: expected . or / after the quoted name")
        body = body[1:]
    return Selector(text, body, source, group, bus)


def parse_field_path(text: str, selector: str = "") -> FieldPath:
    """``a.b[3].c`` (or ``a/b[3]/c``) -> ("a", "b", 3, "c")."""
    out: list[str | int] = []
    for part in re.split(r"[./]", text):
        at = 0
        while at < len(part):
            m = _STEP.match(part, at)
            if m is None or (m.group(1) and at):
                raise SelectorError(
                    f"selector {selector or text!r}: bad field path {text!r}; expected names and [index], "
                    "e.g. linear_acceleration.z or orientation_covariance[0]"
                )
            out.append(m.group(1) if m.group(1) else int(m.group(2)))
            at = m.end()
        if not part:
            raise SelectorError(f"selector {selector or text!r}: empty field name in {text!r}")
    return tuple(out)


def format_field_path(path: FieldPath) -> str:
    """("a", "b", 3, "c") -> ``a.b[3].c``, the form ``suspscan channels`` lists."""
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in path).lstrip(".")


def _split(sel: Selector, name: str) -> FieldPath | None:
    """The field path of ``sel`` if it names a field of source ``name``."""
    if sel.source is not None:
        return parse_field_path(sel.rest, sel.text) if sel.source == name and sel.rest else None
    for sep in "./":
        if sel.rest.startswith(name + sep) and len(sel.rest) > len(name) + 1:
            return parse_field_path(sel.rest[len(name) + 1 :], sel.text)
    return None


def resolve(text: str, names: Iterable[str], columns: bool = False) -> tuple[str, FieldPath] | None:
    """The source and field path a selector names among a log's source ``names``, or
    None when it names none of them. The longest matching name wins; a CSV column
    (``columns``) has no field path."""
    names = list(names)
    if text in names:
        return text, ()
    sel = parse_selector(text)
    if sel.group is not None or sel.bus is not None:
        what = "@GROUP qualifier" if sel.group is not None else "BUS: prefix"
        raise SelectorError(f"selector {text!r}: a {what} applies to MDF and CAN logs only; drop it here")
    if columns:
        return (sel.source, ()) if sel.source in names and not sel.rest else None
    for name in sorted(names, key=len, reverse=True):
        path = _split(sel, name)
        if path is not None:
            return name, path
    return None


def split_for_writing(text: str) -> tuple[str, FieldPath]:
    """Topic and field path of a selector for a log that does not exist yet: the topic
    ends at the first dot (ROS names hold none) unless it is quoted."""
    sel = parse_selector(text)
    if sel.source is not None:
        return sel.source, parse_field_path(sel.rest, text)
    topic, dot, field = sel.rest.partition(".")
    if not topic.startswith("/") or not dot or not field:
        raise SelectorError(f"selector {text!r}: expected TOPIC.FIELD.PATH, e.g. /imu/body.linear_acceleration.z")
    return topic, parse_field_path(field, text)
