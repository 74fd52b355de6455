"""Vector ASC and candump ``-L`` logs read with numpy: every CAN frame of the file as
arrays, no Python object per frame.

The file's bytes are split into whitespace-separated tokens in blocks of about 4 MB of
whole lines (a lookup table marks the whitespace, the token edges are where it changes,
and each token's line is found by a search among the line ends); the columns a frame
needs (time, channel, identifier, length, payload bytes) are then read out of every line
at once, digit by digit, with lookup tables. The result is what python-can's
``ASCReader`` (as :mod:`~suspscan.formats.canlog` opens it: relative times, hex unless
the header says dec) and ``CanutilsLogReader`` give, frame for frame and timestamps to
the bit: a decimal time of up to 18 digits is divided by its power of ten in IEEE
arithmetic, which rounds as Python's ``float()`` of the text does.

ASC: the header (date, ``base hex|dec``, ``timestamps``, comments, ``internal events
logged``) is read line by line as python-can reads it; then classic frames
(``t ch id Rx|Tx d dlc bytes``, a trailing ``x`` for a 29-bit identifier, ``r`` for a
remote frame), CAN FD lines (``t CANFD ch Rx|Tx id [name] brs esi dlc length bytes``),
error frames (classic and FD, counted), and every other line skipped as python-can skips
it (status, statistics, J1939TP, trigger blocks, comments). candump: ``(t) iface
id#data``, ``id##Fdata`` for CAN FD, ``id#R`` for remote frames, error frames (the
error flag with a bus error), with or without candump's ``R``/``T`` direction column.

Whatever python-can would read differently or fail on (a line python-can raises at, a
number written in a way only Python's ``int()`` takes, characters Python calls
whitespace and the table does not, non-ASCII text after the header, an over-long
token) raises :class:`UnhandledError` with the line and the reason; the caller then reads the
file with python-can and says why in a warning.
"""

from __future__ import annotations

import locale
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from suspscan.formats.base import LogError, reason

BLOCK = 1 << 22  # bytes of whole lines tokenised at once
PAD = 64  # bytes after the data, so that a fixed-width read near its end stays inside
HEADER_LINES = 10_000  # an ASC header longer than this is left to python-can


class UnhandledError(Exception):
    """The file holds something this reader leaves to python-can; the message says what."""


def _table(chars: bytes | range, value: np.ndarray | None = None, dtype: type = bool) -> np.ndarray:
    out = np.zeros(256, dtype=dtype) if dtype is bool else np.full(256, 255, dtype=dtype)
    idx = np.frombuffer(bytes(chars), dtype=np.uint8)
    out[idx] = True if value is None else value
    return out


WS = _table(b" \t\n")
# Whitespace to Python's str.split (or a non-ASCII byte) that the tokeniser does not split at.
ODD = _table(bytes([0x0B, 0x0C, 0x1C, 0x1D, 0x1E, 0x1F, *range(0x80, 0x100)]))
DEC = _table(b"0123456789", np.arange(10), np.uint8)  # digit value, 255 for any other byte
HEX = _table(b"0123456789abcdefABCDEF", np.r_[np.arange(16), np.arange(10, 16)], np.uint8)
WORD = _table(b"0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ_")  # \w under re.ASCII
LOWER = np.arange(256, dtype=np.uint8)
LOWER[65:91] += 32
DLC2LEN = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], dtype=np.int64)
EXACT_DIGITS = 18  # decimal digits that an int64 holds for sure
EXACT = 1 << 53  # below this an integer is exact as a float
CAN_ERR_FLAG, CAN_ERR_BUSERROR = 0x20000000, 0x80  # a candump error frame's identifier bits


@dataclass(frozen=True)
class TextFrames:
    """The data frames of an ASC or candump file in file order, as python-can reads them.

    ``t_s`` python-can's timestamps [s]; ``channel`` a code per frame and ``names`` the
    bus name of each code (for ASC the code is python-can's channel number, 0 for the
    file's channel 1, and ``names`` is None); ``can_id``, ``extended``, ``length`` as in
    :class:`~suspscan.formats.canframes.Frames`; ``payload`` every frame's bytes end to
    end, frame ``k``'s from ``start[k]``. ``errors`` and ``remote`` count the error and
    remote frames, which carry no data.
    """

    t_s: np.ndarray
    channel: np.ndarray
    names: list[str] | None
    can_id: np.ndarray
    extended: np.ndarray
    length: np.ndarray
    payload: np.ndarray
    start: np.ndarray
    errors: int
    remote: int

    def rows(self, which: np.ndarray) -> np.ndarray:
        """The payloads of frames ``which`` as zero-padded rows (width: the longest, at least 1)."""
        length = self.length[which].astype(np.int64)
        width = int(length.max(initial=0))
        if width and len(self.length) and np.all(self.length == width):  # one length: a view of rows
            return self.payload.reshape(-1, width)[which]
        data = np.zeros((len(which), max(width, 1)), dtype=np.uint8)
        row, col = np.nonzero(np.arange(data.shape[1]) < length[:, None])
        data[row, col] = self.payload[self.start[which][row] + col]
        return data


# ---------------------------------------------------------------- tokens


@dataclass
class _Tokens:
    """The tokens of a block of whole lines: global byte offsets ``starts`` and their
    ``sizes``, and per line its first token's index, its token count, and its number in
    the file."""

    arr: np.ndarray
    starts: np.ndarray
    sizes: np.ndarray
    first: np.ndarray
    count: np.ndarray
    line0: int

    def at(self, lines: np.ndarray, j: int | np.ndarray) -> np.ndarray:
        """Token ``j`` of each of these lines (which must have more than ``j`` tokens)."""
        return self.first[lines] + j

    def size(self, tok: np.ndarray) -> np.ndarray:
        return self.sizes[tok]

    def end(self, tok: np.ndarray) -> np.ndarray:
        return self.starts[tok] + self.sizes[tok]

    def columns(self, tok: np.ndarray, width: int, skip: int = 0):
        """(column, its bytes of every token, which tokens reach that far) for the first
        ``width`` bytes of the tokens from byte ``skip`` on, no further than the longest."""
        start, size = self.starts[tok] + skip, self.sizes[tok] - skip
        for col in range(min(width, int(size.max(initial=0)))):
            yield col, self.arr[start + col], col < size

    def is_word(self, tok: np.ndarray, word: bytes, fold: bool = False, prefix: bool = False) -> np.ndarray:
        """Whether each token is ``word`` (or starts with it), in any case with ``fold``."""
        size = self.sizes[tok]
        ok = size >= len(word) if prefix else size == len(word)
        start = self.starts[tok[ok]]
        same = np.ones(len(start), dtype=bool)
        for col, char in enumerate(word):
            got = self.arr[start + col]
            same &= (LOWER[got] if fold else got) == char
        ok[ok] = same
        return ok

    def all_of(self, tok: np.ndarray, table: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
        """(whether every byte of each token is in ``table``, tokens too long to tell that)."""
        size = self.sizes[tok]
        ok = np.ones(len(tok), dtype=bool)
        for _, got, inside in self.columns(tok, width):
            ok &= table[got] | ~inside
        return ok & (size <= width), ok & (size > width)

    def where(self, lines: np.ndarray) -> str:
        return f"line {self.line0 + int(lines[0]) + 1}"


def _tokens(arr: np.ndarray, s: int, e: int, line0: int) -> _Tokens:
    """Tokenise ``arr[s:e]``, whole lines ending with a newline."""
    block = arr[s:e]
    newlines = np.flatnonzero(block == 10)
    # Comparisons, not a lookup table (a pass over the bytes costs a tenth). Bytes outside
    # 32-126 but the newlines: control characters, non-ASCII text, tabs, DEL; whitespace is
    # then "below 33" unless a control character other than a tab is there.
    if np.count_nonzero(block - np.uint8(32) > 94) == len(newlines):
        control = np.zeros(0, dtype=np.int64)
    else:
        control = np.flatnonzero((block < 32) & (block != 10) & (block != 9))
        odd = control[ODD[block[control]]]
        if not len(odd) and (block > 127).any():
            odd = np.flatnonzero(block > 127)[:1]
        if len(odd):
            at = s + int(odd[0])
            line = line0 + int(np.count_nonzero(arr[s:at] == 10)) + 1
            raise UnhandledError(f"line {line}: byte {arr[at]:#04x}, whitespace to Python or not ASCII")
    ws = block < 33 if not len(control) else (block == 32) | (block == 10) | (block == 9)
    edges = np.flatnonzero(ws[1:] != ws[:-1]) + 1
    if not ws[0]:
        edges = np.concatenate([[0], edges])
    edges += s
    starts = edges[0::2]
    newlines += s
    begins = np.concatenate([[s], newlines[:-1] + 1])
    first = np.searchsorted(starts, begins)
    count = np.diff(np.append(first, len(starts)))
    return _Tokens(arr, starts, edges[1::2] - starts, first, count, line0)


def _blocks(arr: np.ndarray, start: int, n: int):
    """(begin, end, lines before) of blocks of whole lines of ``arr[start:n]``: each ends
    at the first newline from ``BLOCK`` bytes on (the data ends with a newline)."""
    lines, at = 0, start
    while at < n:
        end = _line_end(arr, min(at + BLOCK, n - 1), n) + 1
        yield at, end, lines
        lines += int(np.count_nonzero(arr[at:end] == 10))
        at = end


def _line_end(arr: np.ndarray, at: int, n: int) -> int:
    """The first newline at or after byte ``at`` (the data ends with one), searched in
    growing windows, not over the rest of the file."""
    size = 4096
    while True:
        found = np.flatnonzero(arr[at : min(at + size, n)] == 10)
        if len(found):
            return at + int(found[0])
        at, size = min(at + size, n - 1), size * 4


def _load(path: Path, container: str) -> tuple[np.ndarray, int]:
    """The file's bytes with universal newlines, a final newline and PAD zeros; its length."""
    try:
        with open(path, "rb") as f:
            n = f.seek(0, 2)
            f.seek(0)
            buf = bytearray(n + 1 + PAD)  # zeros; numpy views it without a copy
            n = f.readinto(memoryview(buf)[:n])
    except OSError as err:
        raise LogError(f"{path}: not a readable {container.upper()} file ({reason(err)})") from err
    if buf.find(b"\r", 0, n) >= 0:  # as Python's text mode reads: \r\n and a lone \r end a line
        raw = bytes(buf[:n]).replace(b"\r\n", b"\n").replace(b"\r", b"\n")
        n = len(raw)
        buf = bytearray(raw + bytes(1 + PAD))
    buf[n:] = bytes(len(buf) - n)
    if n and buf[n - 1] != 10:
        buf[n] = 10
        n += 1
    return np.frombuffer(buf, dtype=np.uint8), n


# ---------------------------------------------------------------- numbers


def _number(tk: _Tokens, tok: np.ndarray, table: np.ndarray, base: int, width: int, cut: np.ndarray | int = 0):
    """(values, ok) of tokens written in ``base`` (``table`` its digits), without their last
    ``cut`` bytes; ok is False for an empty or longer than ``width`` token or another byte."""
    size = tk.sizes[tok] - cut
    ok = (size >= 1) & (size <= width)
    value = np.zeros(len(tok), dtype=np.int64)
    start = tk.starts[tok]
    for col in range(min(width, int(size.max(initial=0)))):
        digit = _value(tk.arr[start + col], table).astype(np.int64)
        inside = col < size
        ok &= (digit != 255) | ~inside
        value = np.where(inside, value * base + digit, value)
    return value, ok


def _value(c: np.ndarray, table: np.ndarray) -> np.ndarray:
    """The digit value of each byte in ``table``'s base, 255 for any other byte, by
    arithmetic (a gather through the table costs several times more)."""
    d = c - np.uint8(48)
    if table is DEC:
        return np.where(d < 10, d, np.uint8(255))
    letter = (c | np.uint8(0x20)) - np.uint8(87)  # "a" and "A": 10
    return np.where(d < 10, d, np.where((letter >= 10) & (letter < 16), letter, np.uint8(255)))


def _decimal(tk: _Tokens, tok: np.ndarray, width: int, skip: int = 0, cut: int = 0):
    """Decimal texts inside tokens (without ``skip`` bytes in front and ``cut`` at the
    end): (their values as Python's float() gives them, whether each is digits and at most
    one dot with a digit, whether it starts and ends with a digit and has one dot, sizes).
    The value is right where the text is digits with at most one dot.

    The texts of one size are read as a matrix, one row each (the times of a log have a
    few sizes), and the digits of the rows whose dot is in one column summed with their
    powers of ten in one product."""
    size = tk.sizes[tok] - skip - cut
    start = tk.starts[tok] + skip
    t = np.zeros(len(tok))
    decimal = np.zeros(len(tok), dtype=bool)
    strict = np.zeros(len(tok), dtype=bool)
    for w in np.unique(size[(size >= 1) & (size <= width)]).tolist():
        rows = np.flatnonzero(size == w)
        text = tk.arr[start[rows][:, None] + np.arange(w)]
        digit = text - np.uint8(48)
        is_digit, is_dot = digit < 10, text == ord(".")
        dots = is_dot.sum(axis=1)
        good = (is_digit | is_dot).all(axis=1) & (dots <= 1) & is_digit.any(axis=1)
        decimal[rows] = good
        strict[rows] = good & (dots == 1) & is_digit[:, 0] & is_digit[:, -1]
        where = np.where(dots == 1, np.argmax(is_dot, axis=1), w)  # the dot's column, w for none
        value = np.zeros(len(rows), dtype=np.int64)
        exact = good & (is_digit.sum(axis=1) <= EXACT_DIGITS)
        for col in np.unique(where[exact]).tolist():  # one column nearly always
            pick = np.flatnonzero(exact & (where == col))
            keep = np.delete(np.arange(w), col) if col < w else np.arange(w)
            power = 10 ** np.arange(len(keep) - 1, -1, -1, dtype=np.int64)
            value[pick] = digit[pick][:, keep].astype(np.int64) @ power  # good rows: digits but at the dot
        decimals = np.where(where < w, w - 1 - where, 0)
        exact &= (value < EXACT) & (decimals <= 22)
        t[rows] = value.astype(np.float64) / 10.0 ** np.minimum(decimals, 22)  # IEEE division rounds as float(text)
        for k in rows[good & ~exact].tolist():  # many digits: Python's own conversion
            t[k] = float(tk.arr[int(start[k]) : int(start[k]) + int(size[k])].tobytes())
    return t, decimal, strict, size


class _Out:
    """Frames gathered block by block."""

    def __init__(self) -> None:
        self.t: list[np.ndarray] = []
        self.channel: list[np.ndarray] = []
        self.can_id: list[np.ndarray] = []
        self.extended: list[np.ndarray] = []
        self.length: list[np.ndarray] = []
        self.payload: list[np.ndarray] = []
        self.errors = self.remote = 0

    def add(self, t, channel, can_id, extended, length, payload) -> None:
        self.t.append(t)
        self.channel.append(channel.astype(np.int64))
        self.can_id.append(can_id.astype(np.uint32))
        self.extended.append(extended)
        self.length.append(length.astype(np.int16))
        self.payload.append(payload.astype(np.uint8))

    def frames(self, names: list[str] | None = None) -> TextFrames:
        def joined(parts: list[np.ndarray], dtype: type) -> np.ndarray:
            return np.concatenate(parts) if parts else np.zeros(0, dtype=dtype)

        length = joined(self.length, np.int16)
        start = np.zeros(len(length), dtype=np.int64)
        np.cumsum(length[:-1], out=start[1:])
        return TextFrames(
            t_s=joined(self.t, np.float64),
            channel=joined(self.channel, np.int64),
            names=names,
            can_id=joined(self.can_id, np.uint32),
            extended=joined(self.extended, bool),
            length=length,
            payload=joined(self.payload, np.uint8),
            start=start,
            errors=self.errors,
            remote=self.remote,
        )


def _payload(tk: _Tokens, lines: np.ndarray, offset: np.ndarray, n: np.ndarray, table: np.ndarray, base: int):
    """The ``n`` byte tokens from token ``offset`` of each line, end to end; raises
    :class:`UnhandledError` where one is no byte in ``base``."""
    total = int(n.sum())
    if not total:
        return np.zeros(0, dtype=np.uint8)
    begin = np.cumsum(n) - n
    tok = np.repeat(tk.first[lines] + offset - begin, n) + np.arange(total)
    if (tk.sizes[tok] == 2).all():  # two digits each, the usual: no loop over columns
        start = tk.starts[tok]
        high, low = _value(tk.arr[start], table).astype(np.int64), _value(tk.arr[start + 1], table).astype(np.int64)
        value, ok = high * base + low, (high != 255) & (low != 255)
    else:
        value, ok = _number(tk, tok, table, base, 3)
    ok &= value <= 255
    if not ok.all():
        bad = np.searchsorted(np.cumsum(n), np.flatnonzero(~ok)[0], side="right")
        raise UnhandledError(f"{tk.where(lines[bad : bad + 1])}: a data byte python-can does not read as a byte")
    return value.astype(np.uint8)


# ---------------------------------------------------------------- ASC

_DATE = re.compile(r"date\s+\w+\s+(?P<datetime_string>.+)", re.IGNORECASE)
_BASE = re.compile(
    r"base\s+(?P<base>hex|dec)(?:\s+timestamps\s+(?P<timestamp_format>absolute|relative))?", re.IGNORECASE
)
_COMMENT = re.compile(r"//.*")
_EVENTS = re.compile(r"(?P<no_events>no)?\s*internal\s+events\s+logged", re.IGNORECASE)


def _asc_header(arr: np.ndarray, n: int) -> tuple[int, int, str]:
    """(byte where the frames start, lines before them, base) of an ASC file, read as
    python-can's ``ASCReader._extract_header`` reads it: date, base, comment lines, up to and
    with the line that ends the header (``internal events logged`` or any other)."""
    raw = memoryview(arr[:n])
    encoding = locale.getpreferredencoding(False)
    at, lines, base = 0, 0, "hex"
    while at < n and lines < HEADER_LINES:
        end = _line_end(arr, at, n)
        try:
            line = bytes(raw[at:end]).decode(encoding).strip()
        except UnicodeDecodeError as err:
            raise UnhandledError(f"line {lines + 1}: not {encoding} text ({err.reason})") from err
        at, lines = end + 1, lines + 1
        if _DATE.match(line):
            continue
        found = _BASE.match(line)
        if found:
            base = found.group("base")
            if base not in ("hex", "dec"):
                raise UnhandledError(f"line {lines}: base {base!r}, which python-can refuses")
            continue
        if _COMMENT.match(line):
            continue
        break  # "internal events logged" or any other line ends the header, and is read with it
    else:
        if at < n:
            raise UnhandledError(f"a header of more than {HEADER_LINES} lines")
    return at, lines, base


def read_asc(path: Path) -> TextFrames:
    """Every CAN frame of a Vector ASC file (see the module's docstring)."""
    arr, n = _load(path, "asc")
    start, header, base = _asc_header(arr, n)
    table, radix = (HEX, 16) if base == "hex" else (DEC, 10)
    out = _Out()
    for s, e, before in _blocks(arr, start, n):
        _asc_block(_tokens(arr, s, e, header + before), table, radix, out)
    return out.frames()


def _require(tk: _Tokens, lines: np.ndarray, bad: np.ndarray, what: str) -> None:
    if bad.any():
        raise UnhandledError(f"{tk.where(lines[bad])}: {what}")


def _asc_block(tk: _Tokens, table: np.ndarray, radix: int, out: _Out) -> None:
    # python-can's ASC_MESSAGE_REGEX: "d+.d+  (d+  (w+  Tx|Rx | ErrorFrame) | CANFD)", then
    # three fields at least; every other line is skipped.
    lines = np.flatnonzero(tk.count >= 3)
    t_all, _, stamp, _ = _decimal(tk, tk.at(lines, 0), 24)  # "d+.d+"
    _, long_stamp = tk.all_of(tk.at(lines, 0), (DEC != 255) | (np.arange(256) == ord(".")), 24)
    _require(tk, lines, long_stamp, "a time of more than 24 characters")
    lines, t_all = lines[stamp], t_all[stamp]
    t1 = tk.at(lines, 1)
    digits, long_digits = tk.all_of(t1, DEC != 255, 24)
    _require(tk, lines, long_digits, "a channel of more than 24 digits")
    fd = tk.is_word(t1, b"CANFD")
    # Classic lines: "t ch ErrorFrame..." or "t ch word Tx|Rx...".
    cls, tc = lines[digits], t_all[digits]
    t2 = tk.at(cls, 2)
    error = tk.is_word(t2, b"errorframe", fold=True, prefix=True)
    word, long_word = tk.all_of(t2, WORD, 32)
    has3 = tk.count[cls] >= 4
    direction = np.zeros(len(cls), dtype=bool)
    direction[has3] = tk.is_word(tk.at(cls[has3], 3), b"tx", True, True) | tk.is_word(
        tk.at(cls[has3], 3), b"rx", True, True
    )
    _require(tk, cls, long_word & direction & ~error, "an identifier of more than 32 characters")
    out.errors += int(np.count_nonzero(error))
    keep = ~error & word & direction
    parts = [_classic(tk, cls[keep], tc[keep], table, radix, out)]
    # CAN FD lines: "t CANFD ch Rx|Tx ..."
    if fd.any():
        parts.append(_fd(tk, lines[fd], t_all[fd], table, radix, out))
    out.add(*_in_line_order(parts))


def _in_line_order(parts: list[tuple]) -> tuple:
    """The frames of several kinds of line (each: lines, time, channel, identifier,
    extended, length, payload) merged in the order of their lines."""
    if len(parts) == 1 or not len(parts[1][0]):
        return parts[0][1:]
    lines, t, channel, can_id, extended, n, payload = (np.concatenate(x) for x in zip(*parts, strict=True))
    order = np.argsort(lines, kind="stable")
    start = np.cumsum(n) - n
    n = n[order]
    total = int(n.sum())
    begin = np.cumsum(n) - n
    payload = payload[np.repeat(start[order] - begin, n) + np.arange(total)]
    return t[order], channel[order], can_id[order], extended[order], n, payload


def _asc_id(tk: _Tokens, lines: np.ndarray, tok: np.ndarray, table: np.ndarray, radix: int):
    """(identifier, extended) of ASC identifier tokens (a trailing x: 29-bit)."""
    extended = LOWER[tk.arr[tk.end(tok) - 1]] == ord("x")
    can_id, ok = _number(tk, tok, table, radix, 10, extended.astype(np.int64))
    ok &= can_id <= 0x1FFFFFFF
    _require(tk, lines, ~ok, "an identifier python-can reads otherwise (or fails on)")
    return can_id, extended


def _channel(tk: _Tokens, lines: np.ndarray, tok: np.ndarray) -> np.ndarray:
    channel, ok = _number(tk, tok, DEC, 10, 9)
    _require(tk, lines, ~ok, "a channel number python-can reads otherwise (or fails on)")
    return channel - 1


def _classic(tk: _Tokens, lines: np.ndarray, t: np.ndarray, table: np.ndarray, radix: int, out: _Out) -> tuple:
    """The data frames of classic frame lines (see :func:`_in_line_order`); remote ones counted."""
    count = tk.count[lines]
    _require(tk, lines, count < 5, "a frame line cut short, where python-can fails")
    channel = _channel(tk, lines, tk.at(lines, 1))
    can_id, extended = _asc_id(tk, lines, tk.at(lines, 2), table, radix)
    remote = LOWER[tk.arr[tk.starts[tk.at(lines, 4)]]] == ord("r")
    out.remote += int(np.count_nonzero(remote))
    data = ~remote
    lines, t, count, channel, can_id, extended = (a[data] for a in (lines, t, count, channel, can_id, extended))
    _require(tk, lines, count < 6, "a data frame without its length, where python-can fails")
    dlc, ok = _number(tk, tk.at(lines, 5), table, radix, 8)
    _require(tk, lines, ~ok, "a DLC python-can reads otherwise (or fails on)")
    n = np.minimum(np.minimum(8, DLC2LEN[np.minimum(dlc, 15)]), count - 6)
    return lines, t, channel, can_id, extended, n, _payload(tk, lines, 6, n, table, radix)


def _fd(tk: _Tokens, lines: np.ndarray, t: np.ndarray, table: np.ndarray, radix: int, out: _Out) -> tuple:
    """The data frames of CAN FD lines (see :func:`_in_line_order`); error and remote ones counted."""
    count = tk.count[lines]
    _require(tk, lines, count < 5, "a CAN FD line cut short, where python-can fails")
    channel = _channel(tk, lines, tk.at(lines, 2))
    error = tk.is_word(tk.at(lines, 4), b"errorframe", fold=True, prefix=True)
    out.errors += int(np.count_nonzero(error))
    lines, t, count, channel = lines[~error], t[~error], count[~error], channel[~error]
    _require(tk, lines, count < 7, "a CAN FD frame cut short, where python-can fails")
    # Without a symbolic name the field after the identifier is the bit rate switch (a digit).
    brs, long_brs = tk.all_of(tk.at(lines, 5), DEC != 255, 32)
    _require(tk, lines, long_brs, "a frame name of more than 32 digits")
    at = np.where(brs, 7, 8)  # the DLC; then the data length, then the data
    _require(tk, lines, count < at + 3, "a CAN FD frame cut short, where python-can fails")
    can_id, extended = _asc_id(tk, lines, tk.at(lines, 4), table, radix)
    _, ok = _number(tk, tk.at(lines, at), table, radix, 8)
    _require(tk, lines, ~ok, "a DLC python-can reads otherwise (or fails on)")
    size, ok = _number(tk, tk.at(lines, at + 1), DEC, 10, 3)
    _require(tk, lines, ~ok | (size > 64), "a data length python-can reads otherwise (or fails on)")
    remote = size == 0
    out.remote += int(np.count_nonzero(remote))
    data = ~remote
    lines, t, count, channel, can_id, extended, size, at = (
        a[data] for a in (lines, t, count, channel, can_id, extended, size, at)
    )
    n = np.minimum(size, count - at - 2)
    return lines, t, channel, can_id, extended, n, _payload(tk, lines, at + 2, n, table, radix)


# ---------------------------------------------------------------- candump


def read_candump(path: Path) -> TextFrames:
    """Every CAN frame of a candump ``-L`` file (see the module's docstring)."""
    arr, n = _load(path, "candump")
    out = _Out()
    names: dict[bytes, int] = {}
    for s, e, before in _blocks(arr, 0, n):
        _candump_block(_tokens(arr, s, e, before), out, names)
    # python-can's channel: an int for digits (so "0" and "00" are one bus), else the text.
    keys: dict[object, int] = {}
    code = np.zeros(len(names), dtype=np.int64)
    labels: list[str] = []
    for text, k in names.items():
        word = text.decode("ascii")
        key: object = int(word) if word.isdigit() else word
        if key not in keys:
            keys[key] = len(labels)
            labels.append(f"CAN{key + 1}" if isinstance(key, int) else word)
        code[k] = keys[key]
    frames = out.frames(labels)
    return TextFrames(**{**frames.__dict__, "channel": code[frames.channel] if len(code) else frames.channel})


def _candump_block(tk: _Tokens, out: _Out, names: dict[bytes, int]) -> None:
    lines = np.flatnonzero(tk.count > 0)
    if not len(lines):
        return
    count = tk.count[lines]
    last = tk.at(lines, count - 1)
    # python-can: a line ending in " R" or " T" has four fields, any other three.
    four = (tk.size(last) == 1) & np.isin(LOWER[tk.arr[tk.starts[last]]], (ord("r"), ord("t")))
    four &= tk.arr[tk.starts[last] - 1] == ord(" ")
    _require(tk, lines, count != np.where(four, 4, 3), "not the fields of a candump -L line, where python-can fails")
    first = tk.at(lines, 0)
    opens = (tk.arr[tk.starts[first]] == ord("(")) & (tk.arr[tk.end(first) - 1] == ord(")"))
    # python-can takes the text inside the brackets as float(): "5", "5." and ".5" are times too.
    t, stamp, _, _ = _decimal(tk, first, 24, 1, 1)
    _require(tk, lines, ~opens | ~stamp, "a time python-can reads otherwise (or fails on)")
    channel = _interfaces(tk, lines, tk.at(lines, 1), names)
    # The frame: id#data, id##Fdata, id#R[dlc].
    t2 = tk.at(lines, 2)
    s2, e2 = tk.starts[t2], tk.end(t2)
    hashes = np.flatnonzero(tk.arr[s2[0] : e2[-1]] == ord("#")) + s2[0]
    k = np.minimum(np.searchsorted(hashes, s2), len(hashes) - 1) if len(hashes) else np.zeros(len(s2), np.int64)
    mark = hashes[k] if len(hashes) else e2
    _require(tk, lines, (mark < s2) | (mark >= e2), "a frame without '#', where python-can fails")
    id_size = mark - s2
    can_id, ok = _span(tk.arr, s2, id_size, HEX, 16, 8)
    _require(tk, lines, ~ok, "an identifier python-can reads otherwise (or fails on)")
    ds = mark + 1
    fd = (ds < e2) & (tk.arr[ds] == ord("#"))
    _require(
        tk, lines, fd & ((ds + 1 >= e2) | (_value(tk.arr[ds + 1], DEC) == 255)), "CAN FD flags python-can fails on"
    )
    ds = np.where(fd, ds + 2, ds)
    remote = (ds < e2) & (LOWER[tk.arr[ds]] == ord("r"))
    if remote.any():  # a remote frame's DLC: decimal digits (or none)
        r = np.flatnonzero(remote)
        _require(
            tk,
            lines[r],
            _digits(tk.arr, ds[r] + 1, e2[r] - ds[r] - 1, DEC) > 0,
            "a remote frame's DLC python-can fails on",
        )
    # The data: hex digit pairs, an odd last digit a byte of its own.
    size = np.where(remote, 0, e2 - ds)
    total = int(size.sum())
    begin = np.cumsum(size) - size
    value = _value(tk.arr[np.repeat(ds - begin, size) + np.arange(total)], HEX)
    bad = np.flatnonzero(value == 255)
    if len(bad):
        row = np.searchsorted(np.cumsum(size), bad[:1], side="right")
        raise UnhandledError(f"{tk.where(lines[row])}: data python-can reads otherwise (or fails on)")
    error = ((can_id & CAN_ERR_FLAG) != 0) & ((can_id & CAN_ERR_BUSERROR) != 0)
    out.errors += int(np.count_nonzero(error))
    out.remote += int(np.count_nonzero(remote & ~error))
    data = ~remote & ~error
    n = (size + 1) // 2
    if (size % 2 == 0).all():  # whole pairs, the usual
        payload = value[0::2].astype(np.int64) * 16 + value[1::2]
        payload = payload[np.repeat(data, n)]
    else:
        at = np.repeat(begin - 2 * (np.cumsum(n) - n), n) + 2 * np.arange(int(n.sum()))
        pair = at + 1 < np.repeat(begin + size, n)
        payload = np.where(pair, value[at].astype(np.int64) * 16 + value[np.minimum(at + 1, total - 1)], value[at])
        payload = payload[np.repeat(data, n)]
    out.add(t[data], channel[data], can_id[data] & 0x1FFFFFFF, id_size[data] > 3, n[data], payload)


def _span(arr: np.ndarray, start: np.ndarray, size: np.ndarray, table: np.ndarray, base: int, width: int):
    """(values, ok) of numbers of ``size`` bytes from ``start`` in ``base``; ok is False for
    none, more than ``width`` or a byte outside ``table``."""
    ok = (size >= 1) & (size <= width)
    value = np.zeros(len(start), dtype=np.int64)
    for col in range(min(width, int(size.max(initial=0)))):
        digit = _value(arr[start + col], table).astype(np.int64)
        inside = col < size
        ok &= (digit != 255) | ~inside
        value = np.where(inside, value * base + digit, value)
    return value, ok


def _digits(arr: np.ndarray, start: np.ndarray, size: np.ndarray, table: np.ndarray) -> np.ndarray:
    """How many of the ``size`` bytes from each ``start`` are outside ``table``."""
    total = int(size.sum())
    begin = np.cumsum(size) - size
    bad = _value(arr[np.repeat(start - begin, size) + np.arange(total)], table) == 255
    seen = np.concatenate([[0], np.cumsum(bad)])
    return seen[begin + size] - seen[begin]


def _interfaces(tk: _Tokens, lines: np.ndarray, tok: np.ndarray, names: dict[bytes, int]) -> np.ndarray:
    """Each line's interface as a number, its text's in ``names`` (numbered in the order first met)."""
    size = tk.size(tok)
    _require(tk, lines, size > 32, "an interface name of more than 32 characters")
    start = tk.starts[tok]
    same = size == size[0]
    for col in range(int(size[0])):
        same &= tk.arr[start + col] == tk.arr[start[0] + col]
    if same.all():  # one interface, the usual
        word = tk.arr[start[0] : start[0] + size[0]].tobytes()
        return np.full(len(tok), names.setdefault(word, len(names)), dtype=np.int64)
    width = int(size.max())
    text = tk.arr[start[:, None] + np.arange(width)]
    text[np.arange(width) >= size[:, None]] = 0
    unique, inverse = np.unique(text.view(f"V{width}").ravel(), return_inverse=True)
    code = np.array([names.setdefault(bytes(u).rstrip(b"\0"), len(names)) for u in unique], dtype=np.int64)
    return code[inverse.ravel()]
