"""Vector BLF files read with numpy: every CAN frame of the file as arrays, no Python
object per frame.

A BLF file is a 144-byte file header (``LOGG``) and a chain of objects, each a 16-byte
base header (``LOBJ``, header size, header version, object size, object type) and its
body, padded by ``object size % 4`` bytes. The top-level objects are LOG_CONTAINERs whose
bodies (zlib or uncompressed) joined end to end hold the inner objects; an inner object
may straddle two containers. The inner objects that carry frames are CAN_MESSAGE (1),
CAN_MESSAGE2 (86), CAN_FD_MESSAGE (100), CAN_FD_MESSAGE_64 (101) and CAN_ERROR_EXT (73),
each after an object header v1 (16 bytes) or v2 (24 bytes) with its flags and timestamp.

The containers are walked in Python (one step per ~128 kB container); the inner objects
are found by a numpy search for ``LOBJ``, chained by their sizes, and their fields are
gathered with fancy indexing. The result matches python-can's ``BLFReader`` frame for
frame, timestamps to the bit (python-can's float seconds), and ends where python-can
would end or fail on a damaged file, without its hang on an object of size zero.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from decimal import Decimal
from pathlib import Path

import numpy as np
from isal import isal_zlib

from suspscan.formats.base import LogError, reason

FILE_HEADER = struct.Struct("<4sL8BQQLL8H8H")  # signature, header size, versions, sizes, counts, start, stop
BASE = struct.Struct("<4sHHLL")  # signature, header size, header version, object size, object type
CONTAINER = struct.Struct("<H6xL4x")  # compression method, uncompressed size
LOBJ = int.from_bytes(b"LOBJ", "little")

LOG_CONTAINER = 10
CAN_MESSAGE, CAN_MESSAGE2, CAN_ERROR_EXT, CAN_FD_MESSAGE, CAN_FD_MESSAGE_64 = 1, 86, 73, 100, 101
BODY = {CAN_MESSAGE: 16, CAN_MESSAGE2: 16, CAN_ERROR_EXT: 32, CAN_FD_MESSAGE: 84, CAN_FD_MESSAGE_64: 40}
"""The fixed part of each frame object's body after its object header [bytes]."""
HEADER = {1: 16, 2: 24}  # object header version -> its size after the base header [bytes]
TEN_MICROSECONDS = 1  # the object header flag of timestamps in 10 us steps (else ns)
EXTENDED = 0x80000000  # the 29-bit identifier flag in a frame's identifier field
REMOTE = 0x80  # the remote-frame bit of a CAN_MESSAGE's or CAN_FD_MESSAGE's flags
REMOTE_FD64 = 0x10  # the same bit in a CAN_FD_MESSAGE_64's flags
WINDOW = 4  # the next object starts at most this many bytes after the previous one ends
SLACK = 128  # zero bytes after the stream, so that a field read near its end stays inside

NEED = np.full((4, 128), BASE.size, dtype=np.int64)
"""The least size of an object [bytes] by header version (0, 3: unknown) and type (127: any other)."""
for _version, _header in HEADER.items():
    NEED[_version] += _header
    for _kind, _body in BODY.items():
        NEED[_version, _kind] += _body

# What ends the chain of inner objects at an object (see _states).
NEXT, END_AFTER, END_BEFORE, DAMAGE_AFTER, DAMAGE_BEFORE = range(5)


@dataclass(frozen=True)
class BlfFrames:
    """The frames of a BLF file in file order, as python-can reads them.

    ``t_s`` python-can's timestamps [s] (float); ``channel`` python-can's channel number
    (0 for the file's channel 1); ``can_id`` the 11- or 29-bit identifier; ``extended``
    whether it is 29-bit; ``remote`` remote frames; ``length`` the payload [bytes].
    ``errors`` counts the error frames (CAN_ERROR_EXT), which carry no data.
    ``damage`` is why the read stopped early (None at the file's end); ``notes`` what
    was skipped on the way.
    """

    t_s: np.ndarray
    channel: np.ndarray
    can_id: np.ndarray
    extended: np.ndarray
    remote: np.ndarray
    length: np.ndarray
    errors: int
    damage: str | None
    notes: list[str]
    stream: np.ndarray = field(repr=False)  # the joined inner objects and SLACK zeros, uint8
    source: np.ndarray = field(repr=False)  # where each frame's payload starts in the stream
    present: np.ndarray = field(repr=False)  # how many payload bytes the object holds (the rest is zero)
    stride: int = field(default=0, repr=False)  # when not 0: source[k] is source[0] + k * stride, for every k

    def rows(self, which: np.ndarray | None = None) -> np.ndarray:
        """The payloads of frames ``which`` (all when None) as zero-padded rows (width: the
        longest, at least 1)."""
        length, present, source = (
            (self.length, self.present, self.source)
            if which is None
            else (self.length[which], self.present[which], self.source[which])
        )
        width = int(length.max(initial=0))
        if width and np.all(present == width):  # every payload whole and of one length
            if which is None and self.stride:  # evenly spaced: one strided copy, no offsets
                start = int(source[0])
                view = self.stream[start : start + self.stride * (len(source) - 1) + width]
                return np.lib.stride_tricks.as_strided(view, (len(source), width), (self.stride, 1)).copy()
            return _gather(self.stream, source, width)
        data = np.zeros((len(length), max(width, 1)), dtype=np.uint8)
        row, col = np.nonzero(np.arange(data.shape[1]) < present[:, None])
        data[row, col] = self.stream[source[row] + col]
        return data


def _gather(stream: np.ndarray, at: np.ndarray, width: int) -> np.ndarray:
    """``width`` bytes from each offset ``at`` as rows, through an integer view where the
    offsets share an alignment (no per-byte index array)."""
    kinds = {8: "<u8", 4: "<u4", 2: "<u2"}
    if width in kinds:
        return _field(stream, at, kinds[width]).view(np.uint8).reshape(-1, width)
    return stream[at[:, None] + np.arange(width)]


def _field(stream: np.ndarray, at: np.ndarray, dtype: str) -> np.ndarray:
    """The little-endian integers of ``dtype`` at byte offsets ``at`` of ``stream``."""
    size = np.dtype(dtype).itemsize
    shift = size.bit_length() - 1  # sizes are powers of two: shifts, not divisions
    phase = at & (size - 1)
    if not len(at) or not phase.any():  # all aligned, the usual case: one view
        return stream[: len(stream) >> shift << shift].view(dtype)[at >> shift]
    out = np.empty(len(at), dtype=dtype)
    for k in np.flatnonzero(np.bincount(phase, minlength=size)).tolist():
        view = stream[k : k + ((len(stream) - k) >> shift << shift)].view(dtype)
        pick = phase == k
        out[pick] = view[(at[pick] - k) >> shift]
    return out


Fields = Callable[[int, str], np.ndarray]
"""The field at this offset of every object, as integers of this dtype."""


def _fields(stream: np.ndarray, at: np.ndarray, size: int) -> Fields:
    """The fields of the objects at ``at``: strided column views when they lie back to back
    with one ``size`` (most files: one message type, so one object size), gathers otherwise."""
    count = len(at)
    gather: Fields = lambda offset, dtype: _field(stream, at + offset, dtype)  # noqa: E731
    if count < 2 or at[-1] + size > len(stream) or at[-1] - at[0] != size * (count - 1) or (np.diff(at) - size).any():
        return gather
    block = stream[int(at[0]) : int(at[0]) + size * count].reshape(count, size)

    def column(offset: int, dtype: str) -> np.ndarray:
        end = offset + np.dtype(dtype).itemsize
        return block[:, offset:end].view(dtype)[:, 0] if end <= size else gather(offset, dtype)

    return column


def _start_time(header: tuple) -> float:
    """The file's start (its SYSTEMTIME: year, month, weekday, day, h, min, s, ms) as
    python-can takes it: UTC seconds, 0 when it is no date."""
    year, month, _, day, hour, minute, second, ms = header[14:22]
    try:
        return datetime(year, month, day, hour, minute, second, ms * 1000, tzinfo=timezone.utc).timestamp()
    except ValueError:
        return 0


Body = tuple[int, memoryview, int, int]
"""A container's body: its byte in the file, its bytes, compression method, uncompressed size."""


def _bodies(raw: bytes, at: int) -> tuple[list[Body], str | None, dict[int, int]]:
    """The body of every LOG_CONTAINER from byte ``at`` on (views of ``raw``), why the walk
    stopped early (None at the end), and how many containers of each unknown compression
    method it skipped. A container cut short gives what it holds."""
    bodies, why, end = [], None, len(raw)
    view = memoryview(raw)
    skipped: dict[int, int] = {}
    while at < end:
        if end - at < BASE.size:
            why = f"an object header cut short at byte {at}"
            break
        signature, _, _, size, kind = BASE.unpack_from(raw, at)
        if signature != b"LOBJ":
            why = f"no object at byte {at}"
            break
        # An object size below its header reads to the end of the file, as python-can does.
        stop = end if size < BASE.size else min(at + size, end)
        start, at = at + BASE.size, stop + size % 4
        if kind != LOG_CONTAINER:
            continue
        if stop - start < CONTAINER.size:
            why = f"a container header cut short at byte {start}"
            break
        method, inflated = CONTAINER.unpack_from(raw, start)
        if method in (0, 2):
            bodies.append((start, view[start + CONTAINER.size : stop], method, inflated))
        else:
            skipped[method] = skipped.get(method, 0) + 1
    return bodies, why, skipped


def _skipped_notes(skipped: dict[int, int], notes: list[str]) -> None:
    for method, n in skipped.items():
        notes.append(f"{n} BLF containers of unknown compression method {method} skipped (python-can skips them too)")


def _part(body: Body) -> bytes | memoryview | str:
    """A container's inner-object bytes, or why it does not inflate."""
    start, data, method, _ = body
    if method == 0:
        return data
    try:
        # ISA-L's inflate (the zlib format, about twice as fast as zlib's here)
        return isal_zlib.decompressobj().decompress(data)
    except isal_zlib.error as err:
        return f"a container that does not inflate at byte {start - BASE.size} ({err})"


def _capacity(bodies: list[Body]) -> int:
    """The inner bytes the containers declare, each at most what deflate can expand its bytes to."""
    return sum(
        len(data) if method == 0 else min(inflated, 1032 * len(data) + 64) for _, data, method, inflated in bodies
    )


def _inflate(bodies: list[Body], why: str | None) -> tuple[np.ndarray, str | None]:
    """The containers' inner bytes one after the other in one array and ``SLACK`` zero
    bytes, up to the first that does not inflate (then its error replaces ``why``).
    Written in place: no list of parts and no join, each a pass over fresh memory."""
    out, pos = np.empty(_capacity(bodies) + SLACK, dtype=np.uint8), 0
    for body in bodies:
        part = _part(body)
        if isinstance(part, str):
            why = part
            break
        if pos + len(part) + SLACK > len(out):  # a header declared less than it holds
            grown = np.empty(2 * len(out) + len(part), dtype=np.uint8)
            grown[:pos] = out[:pos]
            out = grown
        out[pos : pos + len(part)] = np.frombuffer(part, dtype=np.uint8)
        pos += len(part)
    out = out[: pos + SLACK]
    out[pos:] = 0
    return out, why


def _candidates(stream: np.ndarray, phases: range) -> np.ndarray:
    """Every byte offset of these phases (offset % 4) where ``LOBJ`` starts, in order
    (some may be inside payloads)."""
    found = []
    for k in phases:
        words = stream[k : k + (len(stream) - k) // 4 * 4].view("<u4")
        found.append(np.flatnonzero(words == LOBJ) * 4 + k)
    hits = np.concatenate(found)
    return np.sort(hits, kind="stable") if len(found[0]) != len(hits) else hits


def _walk(stream: np.ndarray, n: int) -> tuple[_Objects, np.ndarray, str | None]:
    """The candidates, the chain of objects and its damage (see :func:`_chain`).

    Objects whose sizes are multiples of 4 (all that python-can writes for CAN and CAN FD)
    start at offsets that are multiples of 4: the chain is first sought among those
    candidates alone. It stands if each object is followed right where it ends and the
    chain ends quietly, for then no candidate of another phase could come first.
    """
    objects = _states(stream, n, _candidates(stream, range(1)))
    members, state, damage = _chain(objects)
    step = members[objects.state[members] == NEXT]
    if state != DAMAGE_AFTER and np.array_equal(objects.at[objects.succ[step]], objects.at[step] + objects.size[step]):
        return objects, members, damage
    objects = _states(stream, n, _candidates(stream, range(4)))
    members, _, damage = _chain(objects)
    return objects, members, damage


@dataclass(frozen=True)
class _Objects:
    """The fields of every ``LOBJ`` candidate and how the chain goes on from it; ``n`` is
    the stream's length without its slack [bytes]."""

    n: int
    at: np.ndarray
    version: np.ndarray
    size: np.ndarray
    kind: np.ndarray
    state: np.ndarray
    succ: np.ndarray


def _states(stream: np.ndarray, n: int, at: np.ndarray) -> _Objects:
    """Each candidate's base header, and what follows it as a chain member: the index of
    the next object (NEXT), or the end of the chain after or before it, quietly (END_*: the
    data ends, as python-can ends there) or at a damage (DAMAGE_*)."""
    count = len(at)
    whole = at + BASE.size <= n  # a cut header reads into the slack, then is set apart
    first = int(_field(stream, at[:1] + 8, "<u4")[0]) if count else 0
    get = _fields(stream, at, first)
    # Two reads for three fields: each pass over a large stream costs more than the unpacking.
    version = (get(4, "<u4") >> 16).astype(np.int64)
    word = get(8, "<u8")
    size, kind = (word & 0xFFFFFFFF).astype(np.int64), (word >> 32).astype(np.int64)
    need = NEED[np.minimum(version, 3), np.minimum(kind, len(NEED[0]) - 1)]
    nxt = at + size
    # The next object is nearly always the next candidate: search only for the others.
    following = np.append(at[1:], -1)
    found = following == nxt
    j = np.arange(1, count + 1)
    other = np.flatnonzero(~found)
    j[other] = np.searchsorted(at, nxt[other])
    found[other] = (j[other] < count) & (at[np.minimum(j[other], count - 1)] <= nxt[other] + WINDOW)
    # Later assignments win: a cut object before a too-small one before a found successor.
    state = np.full(count, DAMAGE_AFTER, dtype=np.int8)
    state[nxt + 8 > n] = END_AFTER
    state[found] = NEXT
    state[size < need] = DAMAGE_BEFORE
    state[~whole | (nxt > n)] = END_BEFORE
    return _Objects(n, at, version, size, kind, state, np.where(state == NEXT, j, -1))


def _chain(objects: _Objects) -> tuple[np.ndarray, int, str | None]:
    """The indices of the candidates that are the chain of objects from the first, the
    state that ends it, and its damage (None at the data's end). The loop runs once per break of
    the candidate order (a ``LOBJ`` inside a payload, the end), not once per object."""
    count = len(objects.at)
    if not count or objects.at[0] > WINDOW:
        # python-can looks for the first object in the first 8 bytes, and waits for more if there are fewer.
        quiet = objects.n < 8
        return (
            np.zeros(0, dtype=np.int64),
            END_AFTER if quiet else DAMAGE_AFTER,
            None if quiet else "no object at the start of the data",
        )
    breaks = np.flatnonzero((objects.state != NEXT) | (objects.succ != np.arange(count) + 1))
    runs, i = [], 0
    while True:
        b = int(breaks[np.searchsorted(breaks, i)])  # the last candidate always breaks
        state = int(objects.state[b])
        runs.append(np.arange(i, b + (state != END_BEFORE and state != DAMAGE_BEFORE)))
        if state != NEXT:
            break
        i = int(objects.succ[b])
    at = int(objects.at[b])
    damage = {
        DAMAGE_BEFORE: f"an object of {int(objects.size[b])} bytes at byte {at}, too small for its type",
        DAMAGE_AFTER: f"no object where the one at byte {at} ends",
    }.get(state)
    return np.concatenate(runs), state, damage


def _stamps(get: Fields, start: float) -> np.ndarray:
    """python-can's timestamps [s] of objects (``get`` their fields): the 10 us or 1 ns
    count of their object header as float, plus the file's start."""
    flags = get(BASE.size, "<u4")
    ticks = get(BASE.size + 8, "<u8")
    tens = flags == TEN_MICROSECONDS
    per = np.where(tens, 1e5, 1e9) if tens.any() else 1e9
    t = ticks.astype(np.float64)
    t /= per  # IEEE division rounds as float(Decimal(ticks) * 1e-9) does; in place: no fresh memory
    for k in np.flatnonzero(ticks >= 1 << 53).tolist():  # beyond 2**53 the float of the count rounds
        t[k] = float(Decimal(int(ticks[k])) * (Decimal("1e-5") if flags[k] == TEN_MICROSECONDS else Decimal("1e-9")))
    t += start
    return t


def read(path: Path) -> BlfFrames:
    """Every CAN frame of a BLF file. Raises :class:`LogError` when the file header is not
    a BLF file's; a damage further on ends the frames there (``damage`` says why)."""
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise LogError(f"{path}: not a readable BLF file ({reason(err)})") from err
    if len(raw) < FILE_HEADER.size:
        raise LogError(f"{path}: not a readable BLF file (its header is cut short: {len(raw)} bytes)")
    header = FILE_HEADER.unpack_from(raw)
    if header[0] != b"LOGG":
        raise LogError(f"{path}: not a readable BLF file (no LOGG signature)")
    notes: list[str] = []
    # A header size below the fixed part makes python-can read the rest of the file as header.
    bodies, why, skipped = _bodies(raw, header[1] if header[1] >= FILE_HEADER.size else len(raw))
    uniform = _uniform(bodies, why, _start_time(header), notes)
    if uniform is not None:
        if uniform.damage is None:
            _skipped_notes(skipped, notes)
        return uniform
    stream, damage = _inflate(bodies, why)
    del raw, bodies
    if damage is None:
        _skipped_notes(skipped, notes)
    n = len(stream) - SLACK
    objects, members, inner = _walk(stream, n)
    return _frames(stream, objects, members, _start_time(header), inner or damage, notes)


def _uniform(bodies: list[Body], why: str | None, start: float, notes: list[str]) -> BlfFrames | None:
    """The frames of containers that hold classic CAN objects of one type, header version
    and size, back to back to the end of the data (every file of classic frames python-can
    writes), read container by container as they inflate: the inflated stream is never
    whole in memory, and each object's fields are columns of a view. None (having inflated
    some containers in vain) as soon as the data is not such a stream.

    Such a stream is the chain :func:`_walk` finds (each object followed where it ends, the
    last ending the data), so the frames are those :func:`_frames` gives, field for field.
    """
    capacity, carry, count = _capacity(bodies), b"", 0
    size = version = first = second = 0
    out: dict[str, np.ndarray] = {}
    for body in bodies:
        part = _part(body)
        if isinstance(part, str):
            why = part
            break
        chunk = carry + bytes(part) if carry else part
        if not size:  # the first object tells the stream's type, version and size
            if len(chunk) < BASE.size:
                carry = bytes(chunk)
                continue
            first, second = struct.unpack_from("<QQ", chunk)
            size, version, kind = second & 0xFFFFFFFF, first >> 48, second >> 32
            if first & 0xFFFFFFFF != LOBJ or version not in HEADER or kind not in (CAN_MESSAGE, CAN_MESSAGE2):
                return None
            if size < NEED[version, kind] or size % 8:
                return None
            room = capacity // size + 1
            out = {
                "t_s": np.empty(room, dtype=np.float64),
                "channel": np.empty(room, dtype=np.int64),
                "ident": np.empty(room, dtype=np.uint32),
                "remote": np.empty(room, dtype=bool),
                "length": np.empty(room, dtype=np.int16),
                "data": np.empty((room, 8), dtype=np.uint8),
            }
        whole = len(chunk) // size
        if count + whole > len(out["t_s"]):  # a container declared less than it holds
            return None
        block = np.frombuffer(chunk, dtype=np.uint8, count=whole * size).reshape(whole, size)
        words = block[:, : BASE.size].view("<u8")
        if whole and ((words[:, 0] != first).any() or (words[:, 1] != second).any()):
            return None
        _columns(block, version, start, {key: value[count : count + whole] for key, value in out.items()})
        carry, count = bytes(chunk[whole * size :]), count + whole
    if not size or carry:
        return None
    ident, length = out["ident"][:count], out["length"][:count]
    return BlfFrames(
        t_s=out["t_s"][:count],
        channel=out["channel"][:count],
        can_id=ident & 0x1FFFFFFF,
        extended=(ident & EXTENDED) != 0,
        remote=out["remote"][:count],
        length=length,
        errors=0,
        damage=why,
        notes=notes,
        stream=out["data"][:count].reshape(-1),
        source=np.arange(0, 8 * count, 8, dtype=np.int64),
        present=length,  # every payload whole: python-can pads CAN_MESSAGE data to 8 bytes
        stride=8,
    )


def _columns(block: np.ndarray, version: int, start: float, out: dict[str, np.ndarray]) -> None:
    """The fields of classic CAN objects, one a row of ``block``, into the rows of ``out``."""

    def get(offset: int, dtype: str) -> np.ndarray:
        return block[:, offset : offset + np.dtype(dtype).itemsize].view(dtype)[:, 0]

    body = BASE.size + HEADER[version]
    # channel (u16), flags (u8), dlc (u8), identifier (u32), then the 8 data bytes.
    out["t_s"][:] = _stamps(get, start)
    out["channel"][:] = get(body, "<u2")
    out["channel"] -= 1
    out["ident"][:] = get(body + 4, "<u4")
    remote = out["remote"]
    np.not_equal(get(body + 2, "u1") & REMOTE, 0, out=remote)
    np.minimum(get(body + 3, "u1"), 8, out=out["length"])
    out["length"][remote] = 0  # python-can drops their data
    out["data"][:] = block[:, body + 8 : body + 16]


def _frames(
    stream: np.ndarray, objects: _Objects, members: np.ndarray, start: float, damage: str | None, notes: list[str]
) -> BlfFrames:
    """The frame arrays of the chain's objects."""
    version, kind = objects.version[members], objects.kind[members]
    known = (version == 1) | (version == 2)
    odd = int(np.count_nonzero(~known))
    if odd:
        notes.append(f"{odd} BLF objects of an unknown header version skipped (python-can skips them too)")
    errors = int(np.count_nonzero(known & (kind == CAN_ERROR_EXT)))
    classic = (kind == CAN_MESSAGE) | (kind == CAN_MESSAGE2)
    fd, fd64 = kind == CAN_FD_MESSAGE, kind == CAN_FD_MESSAGE_64
    pick = known & (classic | fd | fd64)
    at, version, classic, fd, fd64 = members[pick], version[pick], classic[pick], fd[pick], fd64[pick]
    base = objects.at[at]
    v2 = version == 2
    if v2.any() and not v2.all():
        get = _fields(stream, base, 0)  # two header sizes: the body fields by gathers
        head = np.where(v2, HEADER[2], HEADER[1])
    else:
        get, head = _fields(stream, base, int(objects.size[at[0]]) if len(at) else 0), HEADER[2 if v2.any() else 1]
    body = base + BASE.size + head
    # channel (u16), flags (u8), dlc (u8), identifier (u32): one 8-byte word.
    word = get(BASE.size + head, "<u8") if np.isscalar(head) else _field(stream, body, "<u8")
    channel = (word & 0xFFFF).astype(np.int64)
    ident = (word >> 32).astype(np.uint32)
    flags = ((word >> 16) & REMOTE).astype(np.uint8)
    length = np.minimum((word >> 24) & 0xFF, 8).astype(np.int64)
    source = body + 8
    if fd.any():
        k = np.flatnonzero(fd)
        length[k], source[k] = np.minimum(stream[body[k] + 14], 64), body[k] + 20
    present = length.copy()
    if fd64.any():
        # FD64 packs its fields differently: one-byte channel and length, flags at 12, data at 40;
        # python-can takes the bytes up to the extended data (or the object's end) and pads with zeros.
        k = np.flatnonzero(fd64)
        channel[k] = stream[body[k]]
        flags[k] = (_field(stream, body[k] + 12, "<u4") & REMOTE_FD64) != 0
        valid = stream[body[k] + 2].astype(np.int64)
        length[k], source[k] = valid, body[k] + 40
        header_size = _field(stream, base[k] + 4, "<u2").astype(np.int64)
        ext = stream[body[k] + 35].astype(np.int64)
        size = np.where(ext > 0, ext, objects.size[at[k]]) - header_size - BODY[CAN_FD_MESSAGE_64]
        present[k] = np.clip(np.minimum(np.minimum(valid, size), objects.n - source[k]), 0, None)
    channel -= 1
    remote = flags != 0
    if remote.any():  # python-can drops their data
        length[remote], present[remote] = 0, 0
    return BlfFrames(
        t_s=_stamps(get, start),
        channel=channel,
        can_id=(ident & 0x1FFFFFFF).astype(np.uint32),
        extended=(ident & EXTENDED) != 0,
        remote=remote,
        length=length.astype(np.int16),
        errors=errors,
        damage=damage,
        notes=notes,
        stream=stream,
        source=source,
        present=present,
    )
