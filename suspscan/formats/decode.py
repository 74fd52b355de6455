"""Numeric fields out of serialised ROS messages: the generic decode and a verified fast
path.

The generic path deserialises every message with rosbags and follows the field path.
The fast path serves message types whose layout is fixed by the message length: at most
one string or sequence in the type (an Imu, whose only string is ``frame_id``). For each
length it probes one message: it re-serialises the message with the field set to two
values whose bytes all differ, and the one run of bytes that changes is the field. Every
message of that length whose encapsulation header matches is then read at once with
numpy. A probe is used only when re-serialising the untouched message gives back its
exact bytes and the probe fits the field's type ((u)int8-64, float32/64, bool), and the
fast values of sampled messages (18 in the first batch of a layout, then the first and
last of every batch) must equal the generic decode bit for bit. Otherwise that length
falls back to the generic path. A message that does not decode gives NaN, counted in the
warnings.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import get_types_from_msg

from suspscan.datatypes import Channel
from suspscan.errors import SuspscanError
from suspscan.formats.base import reason
from suspscan.selectors import FieldPath, format_field_path, resolve


def numeric_fields(msg: Any, prefix: str = "") -> list[str]:
    """Paths of every numeric field of a message, e.g. ``linear_acceleration.z`` or
    ``orientation_covariance[0]``; fixed-size numeric arrays of up to 36 entries are
    listed entry by entry."""
    out: list[str] = []
    # ROS field names are lower case; upper-case names are the definition's constants.
    names = [k for k in getattr(msg, "__dataclass_fields__", {}) if k != "__msgtype__" and not k.isupper()]
    for name in names:
        value = getattr(msg, name)
        path = f"{prefix}{name}"
        if isinstance(value, bool):
            continue
        if isinstance(value, (int, float)):
            out.append(path)
        elif isinstance(value, np.ndarray) and value.dtype.kind in "iuf" and 0 < value.size <= 36:
            out.extend(f"{path}[{i}]" for i in range(value.size))
        elif hasattr(value, "__dataclass_fields__"):
            out.extend(numeric_fields(value, prefix=f"{path}."))
    return out


def topic_fields(codecs: dict[str, Codec | str], topic: str, data: bytes, warnings: list[str]) -> tuple[str, ...]:
    """The numeric fields of a topic, from its first message's payload ``data``. A topic
    whose first message does not decode is marked undecodable in ``codecs``, with a
    warning."""
    codec = codecs[topic]
    if isinstance(codec, str):
        return ()
    try:
        msg = codec.decode(data)
    except Exception as err:  # noqa: BLE001 - the decoding library's errors on a damaged message
        codecs[topic] = f"its first message does not decode ({reason(err)})"
        warnings.append(f"topic {topic}: {codecs[topic]}")
        return ()
    if codec.plain is not None:
        msg = codec.plain(msg)
    return tuple(numeric_fields(_JsonObj(msg) if isinstance(msg, dict) else msg))


class _JsonObj:
    """A JSON message as an attribute object, so that field listing treats it as a
    rosbags message; keys that are not field names are left out."""

    def __init__(self, d: dict[str, Any]) -> None:
        self.__dataclass_fields__ = {k: None for k in d if k.isidentifier() and not k.startswith("__")}
        for k in self.__dataclass_fields__:
            v = d[k]
            if isinstance(v, dict):
                v = _JsonObj(v)
            elif isinstance(v, list) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
                v = np.array(v, dtype=float)
            setattr(self, k, v)


def get_path(msg: Any, path: FieldPath) -> Any:
    for step in path:
        msg = msg[step] if isinstance(step, int) or isinstance(msg, dict) else getattr(msg, step)
    return msg


def set_path(msg: Any, path: FieldPath, value: Any) -> None:
    """Set the field at ``path`` of a message object or a JSON dict."""
    parent = get_path(msg, path[:-1])
    last = path[-1]
    if isinstance(parent, np.ndarray) and not parent.flags.writeable:
        # Deserialised arrays can be views of the message bytes: write into a copy.
        parent = parent.copy()
        set_path(msg, path[:-1], parent)
    if isinstance(last, int) or isinstance(parent, dict):
        parent[last] = value
    else:
        setattr(parent, last, value)


def is_number(value: Any) -> bool:
    """True for the scalar values a field of a numeric type decodes to (bool included)."""
    return isinstance(value, (int, float, np.integer, np.floating, np.bool_))


def kind_of(value: Any) -> str:
    """A word for a non-numeric field value, for error messages."""
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "an array (select one entry with [i])"
    if isinstance(value, dict) or hasattr(value, "__dataclass_fields__"):
        return "a message (select one of its fields)"
    return f"a {type(value).__name__}"


@dataclass(frozen=True)
class Codec:
    """How to read one topic's messages.

    ``decode`` turns payload bytes into a message (a library call: any error it raises
    means a damaged message); ``encode`` is the inverse (None for JSON);
    ``fixed_layout`` says that the message length fixes every field's offset (see
    :func:`ros_codec`), so that the fast path may probe (it needs ``encode``); ``header`` is how many leading
    bytes every message shares with the probe (the CDR encapsulation header, whose
    byte-order flag the fast path must not ignore); ``plain`` turns a decoded message
    into the dicts and lists that field listing walks, for messages that are neither
    rosbags objects nor JSON (protobuf), so that this module needs no codec library.
    """

    msgtype: str
    decode: Callable[[bytes], Any]
    encode: Callable[[Any], bytes] | None = None
    fixed_layout: bool = False
    header: int = 0
    plain: Callable[[Any], Any] | None = None


def _variable_members(store: Any, msgtype: str, limit: int = 2) -> int:
    """How many strings and sequences a message type holds, capped at ``limit``.

    Every type it names is visited once, so a huge fixed array costs nothing; a type that
    is defined nowhere raises KeyError, and so does a type that contains itself.
    """
    memo: dict[str, int] = {}

    def count(node: tuple[Any, Any], inside: tuple[str, ...]) -> int:
        kind, detail = node
        if kind == Nodetype.BASE:
            return int(detail[0] in ("string", "wstring"))
        if kind == Nodetype.NAME:
            if detail in inside:
                raise KeyError(f"{detail} (it contains itself)")
            if detail not in memo:
                memo[detail] = min(limit, sum(count(sub, (*inside, detail)) for _, sub in store.fielddefs[detail][1]))
            return memo[detail]
        if kind == Nodetype.ARRAY:
            return min(limit, count(detail[0], inside) * detail[1])
        count(detail[0], inside)  # a sequence: its element type must exist too
        return limit

    return count((Nodetype.NAME, msgtype), ())


def ros_codec(store: Any, msgtype: str, ros_version: int) -> Codec:
    """The codec of a ROS 1 or ROS 2 (CDR) message type registered in ``store``.

    With at most one string or sequence in the type, a message's length fixes the
    offset of every field, so the fast path may probe one message per length; with more
    (two strings of 3 and 5 bytes, or of 5 and 3), it may not, and every message is
    decoded generically.
    """
    if ros_version == 1:

        def decode(raw: bytes) -> Any:
            return store.deserialize_ros1(raw, msgtype)

        def encode(msg: Any) -> bytes:
            return bytes(store.serialize_ros1(msg, msgtype))

    else:

        def decode(raw: bytes) -> Any:
            return store.deserialize_cdr(raw, msgtype)

        def encode(msg: Any) -> bytes:
            return bytes(store.serialize_cdr(msg, msgtype))

    fixed = _variable_members(store, msgtype) <= 1
    return Codec(msgtype, decode, encode, fixed, 0 if ros_version == 1 else 4)


def register_definition(store: Any, msgtype: str, text: str) -> str | None:
    """Add a message definition (ROS 1 or ROS 2 ``.msg`` text) to a log's own typestore;
    the reason when it cannot be parsed or names a type that is defined nowhere (also
    when an earlier, damaged definition registered it), else None."""
    if msgtype not in store.types:
        try:
            store.register(get_types_from_msg(text, msgtype))
        except Exception as err:  # noqa: BLE001 - rosbags raises several parser errors
            return f"the definition of {msgtype} cannot be parsed ({err or type(err).__name__})"
    try:
        _variable_members(store, msgtype)
    except KeyError as err:
        return f"the definition of {msgtype} refers to an unknown type {err}"
    return None


def _candidates(original: Any) -> list[str]:
    """Little-endian numpy types a field with this decoded value can be stored as."""
    if isinstance(original, (bool, np.bool_)):
        return ["?"]
    if isinstance(original, np.generic):
        return [original.dtype.newbyteorder("<").str]
    if isinstance(original, float):
        return ["<f8", "<f4"]
    if isinstance(original, int):
        return ["<i4", "<u4", "<i8", "<u8", "<i2", "<u2", "|i1", "|u1"]
    return []


def _like(original: Any, value: np.generic) -> Any:
    if isinstance(original, (bool, np.bool_)):
        return bool(value)
    if isinstance(original, np.generic):
        return original.dtype.type(value)
    return value.item()


def _probe(raw: bytes, codec: Codec, path: FieldPath) -> tuple[int, str] | None:
    """Byte offset and numpy type of one field in messages laid out like ``raw``.

    The field is set to two values whose bytes all differ; the two encodings must
    differ in exactly one run of the type's width, hold the values there, and equal
    ``raw`` everywhere else; ``raw``'s bytes there must decode to the original value.
    """
    msg = codec.decode(raw)
    if codec.encode(msg) != raw:
        return None
    original = get_path(msg, path)
    base = np.frombuffer(raw, dtype=np.uint8)
    for dtype in map(np.dtype, _candidates(original)):
        width = dtype.itemsize
        patterns = (b"\x00", b"\x01") if dtype.kind == "b" else (b"\x5a" * width, b"\xa5" * width)
        encoded = []
        for pattern in patterns:
            probe = codec.decode(raw)
            try:
                set_path(probe, path, _like(original, np.frombuffer(pattern, dtype)[0]))
                encoded.append(np.frombuffer(codec.encode(probe), dtype=np.uint8))
            except (OverflowError, ValueError, TypeError, struct.error):
                break
        if len(encoded) < 2 or any(e.size != base.size for e in encoded):
            continue
        diff = np.flatnonzero(encoded[0] != encoded[1])
        if diff.size != width or diff[-1] - diff[0] != width - 1:
            continue
        at = int(diff[0])
        outside = np.ones(base.size, dtype=bool)
        outside[at : at + width] = False
        if not all(np.array_equal(e[outside], base[outside]) for e in encoded):
            continue
        if any(e[at : at + width].tobytes() != p for e, p in zip(encoded, patterns, strict=True)):
            continue
        stored = base[at : at + width].view(dtype)[0]
        if np.float64(stored).tobytes() != np.float64(original).tobytes():
            continue
        return at, dtype.str
    return None


def gather(buf: np.ndarray, at: np.ndarray, dtype: Any, runs: Runs | None = None, out_dtype: Any = None) -> np.ndarray:
    """The values of ``dtype`` that start at the byte offsets ``at`` of a contiguous
    uint8 buffer (no alignment needed; each must leave room for its value, else
    IndexError), as ``out_dtype`` [default: ``dtype``].

    Records of one length lie on a lattice: each run of offsets with one step is copied
    as one strided view, about fifteen times faster than a gather of unaligned values,
    which is the fallback for offsets with no such runs. ``runs`` are those of ``at``
    (:func:`offset_runs`; the same for ``at`` plus a constant, so several fields of the
    same records share them), found here when not given.
    """
    dt = np.dtype(dtype)
    out_dt = dt if out_dtype is None else np.dtype(out_dtype)
    n = len(at)
    if n == 0:
        return np.zeros(0, out_dt)
    if at.min() < 0 or at.max() > buf.size - dt.itemsize:
        raise IndexError("an offset past the end of the buffer")
    if runs is None:
        runs = offset_runs(at)
    if not runs:
        # A view with a one-byte stride: element i is the value at byte i.
        return np.ndarray((buf.size - dt.itemsize + 1,), dt, buffer=buf, strides=(1,))[at].astype(out_dt, copy=False)
    out = np.empty(n, out_dt)
    for i, j, step in runs:  # elements i..j-1, equally spaced
        out[i:j] = np.ndarray((j - i,), dt, buffer=buf, offset=int(at[i]), strides=(step,))
    return out


def lattice_step(at: np.ndarray) -> int | None:
    """The step [B] of byte offsets that are equally spaced and increasing (records of one
    length, or of two channels of one length taking turns), else None; 1 for one offset."""
    n = len(at)
    if n < 2:
        return 1 if n else None
    step = int(at[1] - at[0])
    if step <= 0 or (n > 2 and not (at[1:] - at[:-1] == step).all()):
        return None
    return step


def strided_fields(
    buf: np.ndarray, first: int, step: int, n: int, fields: Sequence[tuple[int, Any]]
) -> np.ndarray | None:
    """``n`` records of ``fields`` ((byte offset in the record, numpy type) each, named
    ``f0``, ``f1``...), the first at byte ``first`` of a uint8 buffer and one every
    ``step`` bytes: one structured view, no copy (each field a strided view of the
    buffer), or None when they do not all lie inside the buffer."""
    dtype = _record_dtype(tuple(fields))
    if n < 1 or step < 1 or first < 0 or first + (n - 1) * step + dtype.itemsize > buf.size:
        return None
    return np.ndarray((n,), dtype, buffer=buf, offset=first, strides=(step,))


@functools.lru_cache(maxsize=256)
def _record_dtype(fields: tuple[tuple[int, Any], ...]) -> np.dtype:
    """The structured type of :func:`strided_fields`: ``f0``... at their offsets."""
    return np.dtype(
        {
            "names": [f"f{i}" for i in range(len(fields))],
            "formats": [dt for _, dt in fields],
            "offsets": [at for at, _ in fields],
            "itemsize": max(at + np.dtype(dt).itemsize for at, dt in fields),
        }
    )


Runs = list[tuple[int, int, int]]
"""[i, j) ranges of byte offsets with one step each, and the step."""


def offset_runs(at: np.ndarray) -> Runs:
    """[i, j) ranges of ``at`` with one positive step each, with the step, or none when
    there are too many of them to be worth it."""
    n = len(at)
    if n < 3:
        return [(0, n, int(at[1] - at[0]) if n == 2 else 1)] if n < 2 or at[1] > at[0] else []
    step = np.diff(at)
    # A new run starts after each change of step (the element shared by two runs goes to the first).
    cuts = np.flatnonzero(step[1:] != step[:-1]) + 2
    if len(cuts) > n // 16 or step.min() <= 0:
        return []
    edges = [0, *cuts.tolist(), n]
    return [(i, j, int(step[i]) if j - i > 1 else 1) for i, j in zip(edges[:-1], edges[1:], strict=True) if j > i]


class FieldExtractor:
    """Pulls numeric fields out of batches of one topic's serialised messages.

    Parameters
    ----------
    codec : Codec
        The topic's decoder (and encoder, for the fast path).
    paths : sequence of field paths
        The fields to extract.
    fast : bool
        Use the verified fast path where the layout allows it.

    A message that does not decode gives NaN in every field; ``damaged`` counts them.
    """

    def __init__(self, codec: Codec, paths: Sequence[FieldPath], fast: bool = True) -> None:
        self.codec = codec
        self.paths = list(paths)
        self.fast = fast and codec.fixed_layout
        self._layouts: dict[int, tuple[bytes, list[tuple[int, str]]] | None] = {}
        self._checked: set[int] = set()
        self.fast_count = 0
        self.generic_count = 0
        self.damaged = 0

    def _layout(self, raw: bytes) -> tuple[bytes, list[tuple[int, str]]] | None:
        n = len(raw)
        if n not in self._layouts:
            try:
                offsets = [_probe(raw, self.codec, p) for p in self.paths]
            except Exception:  # noqa: BLE001 - a message that does not decode has no layout
                offsets = [None]
            ok = all(o is not None for o in offsets)
            self._layouts[n] = (raw[: self.codec.header], offsets) if ok else None
        return self._layouts[n]

    def decode_values(self, raw: bytes) -> list[float] | None:
        """The fields of one message by the generic decode; None when it does not decode."""
        try:
            msg = self.codec.decode(raw)
        except Exception:  # noqa: BLE001 - the reader library's errors on a damaged message
            return None
        return [float(get_path(msg, p)) for p in self.paths]

    def extract_buffer(self, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> list[np.ndarray]:
        """One float64 array per field path, in message order, for the messages at
        ``starts`` with ``lengths`` in one byte buffer ``buf`` (a decompressed chunk, say)."""
        n = len(starts)
        if n == 0:
            return [np.full(0, np.nan) for _ in self.paths]

        def raw(i: int) -> bytes:
            return buf[starts[i] : starts[i] + lengths[i]].tobytes()

        todo = np.ones(n, dtype=bool)
        out: list[np.ndarray] = []
        if self.fast:
            # Nearly always one length per block: no sort then.
            sizes = lengths[:1] if lengths.min() == lengths.max() else np.unique(lengths)
            for length in sizes:
                idx = np.arange(n) if len(sizes) == 1 else np.flatnonzero(lengths == length)
                fast = self._fast_values(buf, starts, idx, raw)
                if fast is None:
                    continue
                idx, values = fast
                if len(idx) == n:
                    out = values  # every message by the fast path: the gathered arrays are the output
                else:
                    out = out or [np.full(n, np.nan) for _ in self.paths]
                    for k, v in enumerate(values):
                        out[k][idx] = v
                todo[idx] = False
                self.fast_count += len(idx)
        out = out or [np.full(n, np.nan) for _ in self.paths]
        rest = np.flatnonzero(todo)
        for i in rest:
            values = self.decode_values(raw(i))
            if values is None:
                self.damaged += 1
                continue
            for k, v in enumerate(values):
                out[k][i] = v
        self.generic_count += len(rest)
        return out

    def _fast_values(
        self, buf: np.ndarray, starts: np.ndarray, idx: np.ndarray, raw: Callable[[int], bytes]
    ) -> tuple[np.ndarray, list[np.ndarray]] | None:
        """The fields of the messages ``idx`` (all of one length) read at their probed
        offsets, verified against the generic decode: (the messages read, one array per
        field), or None when the layout has no probe or fails the check."""
        layout = self._layout(raw(int(idx[0])))
        if layout is None:
            return None
        header, offsets = layout
        base = starts[idx]
        if header:
            # Messages whose encapsulation header differs (another byte order) go to the
            # generic decode.
            kind = f"V{len(header)}"
            same = gather(buf, base, kind) == np.frombuffer(header, kind)[0]
            if not same.all():
                idx, base = idx[same], base[same]
                if not idx.size:
                    return None
        runs = offset_runs(base)  # every field of these messages lies on the same lattice
        values = [gather(buf, base + at, dt, runs, float) for at, dt in offsets]
        if not self._verified(raw, idx, values):
            self._layouts[len(raw(int(idx[0])))] = None
            return None
        return idx, values

    def fast_fields(
        self, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray, step: int | None
    ) -> list[np.ndarray] | None:
        """The fields of messages that all have one length with a probed layout and carry
        the probe's encapsulation header, one array per path in each field's own type,
        or None for any other messages (the exact path sorts those out). Messages
        ``step`` bytes apart (:func:`lattice_step` of ``starts``; None when they are not)
        are read through one structured view, no copy; others are gathered.

        Safe in a worker thread: it only reads the layouts that the calling thread's
        :meth:`extract_buffer` probed. Nothing is verified here: see
        :meth:`accept_gathered`.
        """
        n = len(starts)
        if not self.fast or n == 0:
            return None
        length = int(lengths[0])
        layout = self._layouts.get(length)
        if layout is None or (n > 1 and lengths[-1] != length) or (n > 2 and not (lengths == length).all()):
            return None
        header, offsets = layout
        kind = f"<u{len(header)}" if len(header) in (1, 2, 4, 8) else f"V{len(header)}"
        fields = [*offsets, *([(0, kind)] if header else [])]
        view = None if step is None else strided_fields(buf, int(starts[0]), step, n, fields)
        if view is not None:
            columns = [view[f"f{i}"] for i in range(len(fields))]
        else:
            runs = offset_runs(starts)
            columns = [gather(buf, starts + at, dt, runs) for at, dt in fields]
        if header and not (columns.pop() == np.frombuffer(header, kind)[0]).all():
            return None
        return columns

    def ends_match(self, raw: bytes, values: Sequence[Any]) -> bool:
        """True when the generic decode of one message gives ``values`` (one per path)
        bit for bit: the check of a gathered block's first and last message."""
        try:
            expected = self.decode_values(raw)
        except Exception:  # noqa: BLE001 - in a worker: the exact path on the caller's thread says why, in one line
            return False
        return expected is not None and all(
            np.float64(e).tobytes() == np.float64(v).tobytes() for e, v in zip(expected, values, strict=True)
        )

    def accept_gathered(self, length: int, ends_match: bool) -> bool:
        """Whether a block gathered by a :class:`BlockGatherer` (messages of ``length``
        bytes, its first and last message checked) is taken as :meth:`extract_buffer`
        would take it, counting it in; called in message order.

        False when the layout was refused meanwhile, when the block is the first of its
        layout (whose check of 18 messages :meth:`extract_buffer` makes), or when its
        ends do not match (the layout is refused then): the block then goes to
        :meth:`extract_buffer`.
        """
        if self._layouts.get(length) is None or length not in self._checked:
            return False
        if not ends_match:
            self._layouts[length] = None
            return False
        return True

    def _verified(self, raw: Callable[[int], bytes], idx: np.ndarray, values: list[np.ndarray]) -> bool:
        # The first block of a layout checks 18 messages, every later block its first
        # and last.
        length = len(raw(int(idx[0])))
        picks = {0, len(idx) - 1}
        if length not in self._checked:
            self._checked.add(length)
            picks |= set(np.random.default_rng(len(idx)).integers(0, len(idx), 16).tolist())
        for j in picks:
            expected = self.decode_values(raw(int(idx[j])))
            if expected is None or any(
                np.float64(e).tobytes() != np.float64(v[j]).tobytes() for e, v in zip(expected, values, strict=True)
            ):
                return False
        return True


STAMP_PATHS: tuple[FieldPath, FieldPath] = (("header", "stamp", "sec"), ("header", "stamp", "nanosec"))


def has_header_stamp(msg: Any) -> bool:
    """True when a message has ``header.stamp`` (as std_msgs/Header does)."""
    if isinstance(msg, dict):
        return isinstance(msg.get("header"), dict) and isinstance(msg["header"].get("stamp"), dict)
    header = getattr(msg, "header", None)
    return header is not None and hasattr(getattr(header, "stamp", None), "sec")


def header_frame(msg: Any) -> str | None:
    """A message's ``header.frame_id``, or None when it has none."""
    header = msg.get("header") if isinstance(msg, dict) else getattr(msg, "header", None)
    frame = header.get("frame_id") if isinstance(header, dict) else getattr(header, "frame_id", None)
    return frame if isinstance(frame, str) else None


class ChannelCollector:
    """Accumulates one log's messages topic by topic and extracts the selected fields in
    batches, so that memory stays bounded by the batch, not the log.

    ``selectors`` are selector strings; :meth:`bind` ties them to topics as the reader
    learns the topic names (the longest matching topic wins when all are bound at once).
    ``codecs`` maps a topic to its :class:`Codec`, or to the reason it cannot be read.
    """

    def __init__(
        self,
        selectors: Sequence[str],
        codecs: dict[str, Codec | str],
        fast: bool = True,
        batch: int = 50_000,
    ) -> None:
        self.pending = list(dict.fromkeys(selectors))
        self.by_topic: dict[str, list[tuple[str, FieldPath]]] = {}
        self.codecs = codecs
        self.fast = fast
        self.batch = batch
        self._raws: dict[str, list[bytes]] = {}
        self._times: dict[str, list[int]] = {}
        self._parts: dict[str, list[list[np.ndarray]]] = {}
        self._reserved: dict[str, int] = {}
        self._store: dict[str, list[np.ndarray]] = {}
        self._filled: dict[str, int] = {}
        self._extractors: dict[str, FieldExtractor] = {}
        self._stamped: dict[str, bool] = {}
        self._frames: dict[str, str | None] = {}

    def bind_all(self, topics: Sequence[str]) -> None:
        """Bind selectors knowing every topic name: the longest matching topic wins."""
        for sel in list(self.pending):
            found = resolve(sel, topics)
            if found is not None:
                self._bind(sel, *found)

    def bind(self, topic: str) -> bool:
        """Tie the pending selectors that name ``topic`` to it; True when it is wanted."""
        for sel in list(self.pending):
            found = resolve(sel, [topic])
            if found is not None:
                self._bind(sel, *found)
        return topic in self.by_topic

    def _bind(self, sel: str, topic: str, path: FieldPath) -> None:
        self.by_topic.setdefault(topic, []).append((sel, path))
        self._raws.setdefault(topic, [])
        self._times.setdefault(topic, [])
        self._parts.setdefault(topic, [])
        self.pending.remove(sel)

    def reserve(self, counts: dict[str, int]) -> None:
        """Message counts to expect per topic (an MCAP file's statistics, capped by the
        reader): the blocks are copied into arrays of that length as they come, instead
        of being kept and joined at the end, which held a topic twice and left the heap
        fragmented. A topic with more messages than reserved keeps the rest as blocks."""
        self._reserved.update(counts)

    def check_decodable(self, path: Any) -> None:
        """Refuse selected topics whose messages cannot be decoded, naming the reason."""
        for topic in self.by_topic:
            codec = self.codecs.get(topic)
            if not isinstance(codec, Codec):
                why = codec or "its message type is unknown"
                raise SuspscanError(f"{path}: topic {topic} cannot be decoded: {why}")

    @property
    def topics(self) -> set[str]:
        return set(self.by_topic)

    def add(self, topic: str, log_ns: int, raw: bytes) -> None:
        raws = self._raws[topic]
        raws.append(raw)
        self._times[topic].append(log_ns)
        if len(raws) >= self.batch:
            self._flush(topic)

    def add_block(
        self, topic: str, log_ns: np.ndarray, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray
    ) -> None:
        """Add many messages at once: ``lengths`` bytes at ``starts`` in ``buf``."""
        self._flush(topic)
        if len(starts):
            self._extract(topic, buf, starts, lengths, np.asarray(log_ns, dtype=np.int64))

    def _flush(self, topic: str) -> None:
        raws = self._raws[topic]
        if not raws:
            return
        lengths = np.fromiter(map(len, raws), dtype=np.int64, count=len(raws))
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        buf = np.frombuffer(b"".join(raws), dtype=np.uint8)
        self._extract(topic, buf, starts, lengths, np.array(self._times[topic], dtype=np.int64))
        self._raws[topic] = []
        self._times[topic] = []

    def _first_message(self, topic: str, codec: Codec, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> Any:
        for i in range(min(len(starts), 100)):
            try:
                return codec.decode(buf[starts[i] : starts[i] + lengths[i]].tobytes())
            except Exception:  # noqa: BLE001, S112 - a damaged message: try the next one
                continue
        raise SuspscanError(f"topic {topic}: its messages do not decode as {codec.msgtype}")

    def _extract(
        self, topic: str, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray, log_ns: np.ndarray
    ) -> None:
        if topic not in self._extractors:
            codec = self.codecs[topic]
            assert isinstance(codec, Codec)
            msg = self._first_message(topic, codec, buf, starts, lengths)
            for sel, path in self.by_topic[topic]:
                try:
                    value = get_path(msg, path)
                except (AttributeError, KeyError, IndexError, TypeError) as err:
                    raise FieldError(f"{sel}: no such numeric field in {codec.msgtype} ({err})") from err
                if not is_number(value):
                    raise SuspscanError(
                        f"selector {sel!r}: field {format_field_path(path)} of {codec.msgtype} is {kind_of(value)}, "
                        "not a number; `suspscan channels` lists the numeric fields"
                    )
            self._stamped[topic] = has_header_stamp(msg)
            self._frames[topic] = header_frame(msg)
            paths = [p for _, p in self.by_topic[topic]] + (list(STAMP_PATHS) if self._stamped[topic] else [])
            self._extractors[topic] = FieldExtractor(codec, paths, self.fast)
        try:
            columns = self._extractors[topic].extract_buffer(buf, starts, lengths)
        except (AttributeError, KeyError, IndexError, TypeError, ValueError) as err:
            # The first message had the field; a later one lacks it or holds no number.
            sels = ", ".join(sel for sel, _ in self.by_topic[topic])
            raise SuspscanError(f"{sels}: a later message of {topic} has no number in this field ({err})") from err
        self._keep(topic, self._final(topic, columns, log_ns))

    def _final(self, topic: str, columns: list[np.ndarray], log_ns: np.ndarray) -> list[np.ndarray]:
        """A block's columns as the topic keeps them: the selected fields' values, the
        header stamps [ns] (from the seconds and nanoseconds columns) where the type has
        them, and the log times [ns]."""
        k = len(self.by_topic[topic])
        if self._stamped[topic]:
            return [*columns[:k], _header_ns(columns[k], columns[k + 1]), log_ns]
        return [*columns[:k], log_ns]

    def gatherer(self, topic: str, count: int, at: int | None) -> BlockGatherer | None:
        """A :class:`BlockGatherer` for a block of at most ``count`` messages of ``topic``,
        expected at ``at`` in the topic's reserved arrays (the messages of the blocks
        before it), or None while the fast path cannot serve the topic (its first block
        not extracted yet, no fast path). For a worker thread, ahead of :meth:`add_gathered`."""
        extractor = self._extractors.get(topic)
        if extractor is None or not extractor.fast or count <= 0:
            return None
        return BlockGatherer(
            extractor, len(self.by_topic[topic]), self._stamped[topic], self._store.get(topic), count, at
        )

    def add_gathered(
        self,
        blocks: Sequence[tuple[str, np.ndarray, Callable[[], np.ndarray], np.ndarray, np.ndarray, Gathered | None]],
    ) -> None:
        """Add a group of blocks in message order, as :meth:`add_block` would one by one:
        (topic, log times [ns], a function giving the buffer, starts, lengths, the
        block's :meth:`BlockGatherer.result` or None); the buffer is asked for only when
        a block goes to the exact path.

        A gathered block already in its place in the reserved arrays is checked and
        counted in without a copy; one whose expected place was wrong (an earlier chunk
        was damaged, a topic outgrew its reservation) is copied out first, so that the
        blocks placed before it cannot overwrite it.
        """
        expected = {}
        misplaced = False
        for topic, _, _, starts, _, got in blocks:
            at = expected.get(topic, self._filled.get(topic, 0))
            if got is not None and got.at is not None and (got.at != at or self._parts[topic]):
                misplaced = True
            expected[topic] = at + len(starts)
        if misplaced:
            for *_, got in blocks:
                if got is not None and got.at is not None:
                    got.columns = [c.copy() for c in got.columns]
                    got.at = None
        for topic, log_ns, buf, starts, lengths, got in blocks:
            self._flush(topic)
            if not len(starts):
                continue
            extractor = self._extractors.get(topic)
            if got is None or extractor is None or not extractor.accept_gathered(got.length, got.ends_match):
                self._extract(topic, buf(), starts, lengths, np.asarray(log_ns, dtype=np.int64))
                continue
            extractor.fast_count += len(starts)
            if got.at is not None:
                self._filled[topic] += len(starts)  # written in place by the gatherer
            else:
                self._keep(topic, got.columns)

    def _keep(self, topic: str, columns: list[np.ndarray]) -> None:
        """Copy a block's columns into the topic's reserved arrays while they have room,
        else keep it whole (and every later block, so that the order holds)."""
        n = len(columns[0])
        if topic not in self._store and self._reserved.get(topic, 0) > 0:
            try:
                self._store[topic] = [np.empty(self._reserved[topic], c.dtype) for c in columns]
            except (MemoryError, ValueError, OverflowError):  # beyond what numpy can allocate
                self._reserved[topic] = 0
            self._filled[topic] = 0
        store, at = self._store.get(topic), self._filled.get(topic, 0)
        if store is not None and not self._parts[topic] and at + n <= len(store[0]):
            for a, c in zip(store, columns, strict=True):
                a[at : at + n] = c
            self._filled[topic] = at + n
        else:
            self._parts[topic].append(columns)

    def finish(self) -> dict[str, Channel]:
        """The :class:`~suspscan.datatypes.Channel` of every bound selector (empty where
        its topic had no messages)."""
        out = {}
        for topic in self.by_topic:
            self._flush(topic)
            parts = self._parts.pop(topic)
            if topic in self._store:
                n = self._filled[topic]
                # A file that promised more than it held (damaged chunks): not kept at its promise.
                parts.insert(0, [a[:n] if n > 0.9 * len(a) else a[:n].copy() for a in self._store.pop(topic)])
            out.update(self._channels(topic, parts))
        return out

    def take(self) -> dict[str, Channel]:
        """The channels of the messages added since the last take, every bound selector's
        (empty where none came), and forget those messages: the extraction state (the
        probed layouts, the damaged count, each topic's stamps and frame) is kept, so that
        the takes of a log read piece by piece join into what :meth:`finish` gives. For a
        collector without :meth:`reserve`."""
        if self._reserved:
            raise ValueError("take() is for a collector without reserved arrays")
        out = {}
        for topic in self.by_topic:
            self._flush(topic)
            parts, self._parts[topic] = self._parts[topic], []
            out.update(self._channels(topic, parts))
        return out

    def extracted(self, topic: str) -> bool:
        """True once a block of ``topic`` was extracted: its stamps and frame are known."""
        return topic in self._extractors

    def _channels(self, topic: str, parts: list[list[np.ndarray]]) -> dict[str, Channel]:
        """The channels of a topic's selectors from its blocks' columns (empty arrays for
        none: header stamps then only where the topic's first block had them)."""
        sels = self.by_topic[topic]
        codec = self.codecs.get(topic)
        msgtype = codec.msgtype if isinstance(codec, Codec) else ""
        if not parts:
            empty = np.zeros(0, dtype=np.int64) if self._stamped.get(topic) else None
            frame = self._frames.get(topic)
            return {sel: Channel(sel, msgtype, np.zeros(0, np.int64), np.zeros(0), empty, frame) for sel, _ in sels}
        cols = parts[0] if len(parts) == 1 else _columns(parts)
        log_ns = cols[-1]
        header_ns = cols[len(sels)] if self._stamped[topic] else None
        return {
            sel: Channel(sel, msgtype, log_ns, cols[k], header_ns, self._frames.get(topic))
            for k, (sel, _) in enumerate(sels)
        }

    def warnings(self) -> list[str]:
        """What the extraction had to skip: messages that do not decode."""
        return [
            f"topic {topic}: {ex.damaged} messages do not decode and are skipped (NaN)"
            for topic, ex in self._extractors.items()
            if ex.damaged
        ]

    def stats(self) -> tuple[int, int]:
        """Messages decoded by the fast path and by the generic path."""
        ex = self._extractors.values()
        return sum(e.fast_count for e in ex), sum(e.generic_count for e in ex)


def _columns(parts: list[list[np.ndarray]]) -> list[np.ndarray]:
    """The blocks' columns joined, each column's blocks released once joined: an hour
    of a topic is held about once while it is put together, not twice."""
    out = []
    for k in range(len(parts[0])):
        out.append(np.concatenate([p[k] for p in parts]))
        for p in parts:
            p[k] = _EMPTY
    return out


_EMPTY = np.zeros(0)


def _header_ns(sec: np.ndarray, nsec: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Header stamps [ns] from their seconds and nanoseconds (float columns, NaN where a
    message did not decode: 0 there), into ``out`` (int64) where given."""
    with np.errstate(invalid="ignore"):  # NaN casts to any integer: set to 0 below
        if out is None:
            out = sec.astype(np.int64)
        else:
            out[:] = sec
        out *= 1_000_000_000
        out += nsec.astype(np.int64)
    bad = ~(np.isfinite(sec) & np.isfinite(nsec))
    if bad.any():
        out[bad] = 0
    return out


class BlockGatherer:
    """Fills one block's columns by the fast path, a part (a chunk's messages) at a time
    while the part is still in the cache, in a worker thread: the columns as the topic
    keeps them (values, header stamps [ns] where it has them, log times [ns]) in its
    reserved arrays where the block fits at ``at``, else in arrays of its own.

    Every part must have the block's one length, lie on a lattice and have a layout
    probed already (:meth:`FieldExtractor.fast_fields`), else the block is left to the
    exact path. The block's first and last message are checked against the generic
    decode here, as :meth:`FieldExtractor.extract_buffer` checks every later block.
    """

    def __init__(
        self,
        extractor: FieldExtractor,
        k: int,
        stamped: bool,
        store: list[np.ndarray] | None,
        count: int,
        at: int | None,
    ) -> None:
        self.extractor = extractor
        self.k = k
        self.stamped = stamped
        self.at = at if store is not None and at is not None and 0 <= at and at + count <= len(store[0]) else None
        if self.at is not None and store is not None:
            self.columns = [a[self.at : self.at + count] for a in store]
        else:
            self.columns = [np.empty(count) for _ in range(k)] + [np.empty(count, np.int64) for _ in range(stamped + 1)]
        self.filled = 0
        self.length = -1
        self.ok = True
        # (raw bytes, stamps as read) of the block's first and last message so far
        self.ends: list[tuple[bytes, list[Any]]] = []

    def add(
        self, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray, step: int | None, log_ns: np.ndarray
    ) -> None:
        """Gather one part: the messages at ``starts`` (``step`` bytes apart, or None)
        with ``lengths`` in ``buf``, with their log times [ns]."""
        n = len(starts)
        if not self.ok or n == 0:
            return
        if self.filled == 0:
            self.length = int(lengths[0])
        fields = None
        if int(lengths[0]) == self.length and self.filled + n <= len(self.columns[0]):
            fields = self.extractor.fast_fields(buf, starts, lengths, step)
        if fields is None:
            self.ok = False
            return
        part = slice(self.filled, self.filled + n)
        k = self.k
        for j in range(k):
            np.copyto(self.columns[j][part], fields[j], casting="unsafe")
        if self.stamped:
            sec, nsec = fields[k], fields[k + 1]
            header = self.columns[k][part]
            if sec.dtype.kind in "iu" and nsec.dtype.kind in "iu" and max(sec.itemsize, nsec.itemsize) <= 4:
                # Exact through float64 too, as the exact path reads them.
                np.multiply(sec, 1_000_000_000, out=header, dtype=np.int64)
                header += nsec
            else:
                _header_ns(sec.astype(float), nsec.astype(float), header)
        self.columns[-1][part] = log_ns
        for i in (0, n - 1) if self.filled == 0 else (n - 1,):
            raw = buf[starts[i] : starts[i] + lengths[i]].tobytes()
            stamps = [sec[i], nsec[i]] if self.stamped else []
            if len(self.ends) == 2:
                self.ends.pop()
            self.ends.append((raw, stamps))
        self.filled += n

    def result(self) -> Gathered | None:
        """The block's columns, or None when the fast path could not serve all of it."""
        if not self.ok or self.filled == 0:
            return None
        n = self.filled
        match = all(
            self.extractor.ends_match(raw, [*(c[i] for c in self.columns[: self.k]), *stamps])
            for i, (raw, stamps) in zip((0, n - 1), self.ends, strict=False)
        )
        return Gathered([c[:n] for c in self.columns], self.at, self.length, match)


@dataclass
class Gathered:
    """A block's columns read by a :class:`BlockGatherer`: as the topic keeps them
    (values, header stamps [ns] where it has them, log times [ns]), where they were
    written in the topic's reserved arrays (None: arrays of their own), the block's one
    message length [B], and whether its first and last message match the generic decode."""

    columns: list[np.ndarray]
    at: int | None
    length: int
    ends_match: bool


class FieldError(SuspscanError, ValueError):
    """A selector names a field the message type does not have."""
