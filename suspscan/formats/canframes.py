"""CAN frames and the DBC signals in them, decoded and packed with numpy.

The container (BLF, ASC, candump, MDF bus logging) is read by its own library into
:class:`Frames`, plain arrays of every frame; this module turns the frames of one message
into its signals' physical values, all frames at once. cantools parses the DBC, and its
``decode_message`` called per frame is the reference that the tests compare with.

Bits: a little-endian (Intel, ``@1``) signal's DBC start bit is its least significant
bit, counted from bit 0 of byte 0; a big-endian (Motorola, ``@0``) signal's start bit is
its most significant bit in the same numbering, and its bits run down to bit 0 of a byte
and on from bit 7 of the next. Either way a signal of up to 57 bits lies inside the
8 bytes from its start bit's byte, read as one little- or big-endian 64-bit word.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.errors import SuspscanError
from suspscan.formats.base import reason
from suspscan.formats.extras import need

WINDOW = 8  # bytes read as one 64-bit word per signal
ROUGHER = 16.0  # a decoding this many times rougher than its byte swap is suspect
SWAP_CHECK_FRAMES = 100_000


@dataclass(frozen=True)
class Frames:
    """CAN frames in file order.

    ``t_ns`` log times [ns]; ``can_id`` the 11- or 29-bit identifier and ``extended``
    whether it is 29-bit; ``bus`` the bus name of each frame's index into ``buses``;
    ``length`` the payload bytes; ``data`` the payloads, one row each, zero-padded.
    """

    t_ns: np.ndarray
    can_id: np.ndarray
    extended: np.ndarray
    bus: np.ndarray
    length: np.ndarray
    data: np.ndarray
    buses: tuple[str, ...]

    def subset(self, rows: np.ndarray, data: np.ndarray) -> Frames:
        """The frames at ``rows`` (indexes in file order), with their payloads ``data``."""
        return Frames(
            self.t_ns[rows], self.can_id[rows], self.extended[rows], self.bus[rows], self.length[rows], data, self.buses
        )


@dataclass(frozen=True)
class SignalLayout:
    """Where a DBC signal lies in its message and how its raw value scales.

    ``byte`` is the first byte of the 64-bit word that holds the signal and ``shift``
    the position of its least significant bit in that word; ``end_byte`` is one past its
    last byte (a shorter frame cannot carry it).
    """

    name: str
    length: int
    little_endian: bool
    signed: bool
    is_float: bool
    scale: float
    offset: float
    unit: str
    byte: int
    shift: int
    end_byte: int
    multiplexer: str | None
    multiplexer_ids: tuple[int, ...]

    @property
    def mask(self) -> np.uint64:
        return np.uint64((1 << self.length) - 1)

    @property
    def resolution(self) -> float:
        """One raw step in physical units."""
        return abs(self.scale)


def layout(signal: Any) -> SignalLayout:
    """The :class:`SignalLayout` of a cantools signal; refuses what suspscan cannot read."""
    start, length = int(signal.start), int(signal.length)
    little = signal.byte_order == "little_endian"
    if little:
        byte, shift = start // 8, start % 8
        end = (start + length - 1) // 8 + 1
    else:
        # The MSB is bit start % 8 of byte start // 8: bit 56 + that in the big-endian word.
        byte, msb = start // 8, WINDOW * 8 - 8 + start % 8
        shift = msb - (length - 1)
        end = byte + 1 + max(0, -(-(length - (start % 8 + 1)) // 8))
    if shift < 0 or shift + length > 64:
        raise SuspscanError(
            f"signal {signal.name}: {length} bits from start bit {start} span more than 8 bytes; "
            "suspscan reads signals within 8 bytes"
        )
    if signal.is_float and length not in (32, 64):
        raise SuspscanError(f"signal {signal.name}: a float signal of {length} bits; expected 32 or 64")
    mux = signal.multiplexer_signal if signal.multiplexer_ids else None
    return SignalLayout(
        name=signal.name,
        length=length,
        little_endian=little,
        signed=bool(signal.is_signed),
        is_float=bool(signal.is_float),
        scale=float(signal.scale),
        offset=float(signal.offset),
        unit=str(signal.unit or ""),
        byte=byte,
        shift=shift,
        end_byte=end,
        multiplexer=mux,
        multiplexer_ids=tuple(int(i) for i in signal.multiplexer_ids or ()),
    )


def _words(data: np.ndarray, lay: SignalLayout) -> np.ndarray:
    """The 64-bit word holding the signal in every row of ``data`` (zero beyond a row)."""
    dtype = "<u8" if lay.little_endian else ">u8"
    if data.shape[1] >= lay.byte + WINDOW:
        window = np.ascontiguousarray(data[:, lay.byte : lay.byte + WINDOW])  # no copy for a whole 8-byte frame
    else:
        window = np.zeros((len(data), WINDOW), dtype=np.uint8)
        part = data[:, lay.byte : lay.byte + WINDOW]
        window[:, : part.shape[1]] = part
    return window.view(dtype)[:, 0].astype(np.uint64, copy=False)


def raw_values(data: np.ndarray, lay: SignalLayout) -> np.ndarray:
    """The unsigned raw bits of a signal in every row of ``data``, as uint64."""
    return (_words(data, lay) >> np.uint64(lay.shift)) & lay.mask


def physical(raw: np.ndarray, lay: SignalLayout) -> np.ndarray:
    """Raw bits to physical values: two's complement or IEEE float, then factor and offset."""
    if lay.is_float:
        with np.errstate(invalid="ignore"):  # a signalling NaN in the bits stays a NaN
            value = raw.astype(np.uint32).view(np.float32).astype(float) if lay.length == 32 else raw.view(np.float64)
    elif lay.signed:
        value = raw.astype(np.int64)
        value = np.where(value >= 1 << (lay.length - 1), value - (1 << lay.length), value).astype(float)
    else:
        value = raw.astype(float)
    return value * lay.scale + lay.offset


def decode(data: np.ndarray, length: np.ndarray, lay: SignalLayout, message: Any) -> tuple[np.ndarray, np.ndarray]:
    """A signal in the frames of its message: (which frames carry it, physical values).

    A frame too short for the signal does not carry it, nor one whose multiplexer
    selects another signal set (nested multiplexers are followed up the chain).
    """
    carried = length >= lay.end_byte
    current = lay
    while current.multiplexer is not None:
        mux = layout(message.get_signal_by_name(current.multiplexer))
        carried &= (length >= mux.end_byte) & np.isin(raw_values(data, mux), np.array(current.multiplexer_ids))
        current = mux
    return carried, physical(raw_values(data, lay), lay)


def pack(data: np.ndarray, lay: SignalLayout, values: np.ndarray) -> None:
    """Write physical ``values`` into the signal's bits of every row of ``data`` in place,
    rounded to the raw step and held within the raw range, as an ECU would send them;
    the other bits are kept."""
    if lay.is_float:
        raise SuspscanError(f"signal {lay.name}: writing float signals is not supported")
    steps = np.rint((np.asarray(values, dtype=float) - lay.offset) / lay.scale)
    low, high = (-(1 << (lay.length - 1)), (1 << (lay.length - 1)) - 1) if lay.signed else (0, (1 << lay.length) - 1)
    raw = np.clip(steps, low, high).astype(np.int64).astype(np.uint64) & lay.mask
    words = _words(data, lay) & ~(lay.mask << np.uint64(lay.shift)) | (raw << np.uint64(lay.shift))
    stored = words.astype("<u8" if lay.little_endian else ">u8").view(np.uint8).reshape(-1, WINDOW)
    width = min(WINDOW, data.shape[1] - lay.byte)
    data[:, lay.byte : lay.byte + width] = stored[:, :width]


def looks_byte_swapped(values: np.ndarray, data: np.ndarray, lay: SignalLayout) -> bool:
    """True when a whole-byte integer signal of 16 bits or more reads far smoother in
    the other byte order: the sign of a DBC whose ``@0``/``@1`` does not match the ECU."""
    whole_bytes = lay.length % 8 == 0 and lay.shift % 8 == 0
    if lay.is_float or not whole_bytes or lay.length < 16 or len(values) < 100:
        return False
    # Either way the signal's bytes start at lay.byte; the other order reads the same bytes.
    little = not lay.little_endian
    swapped = SignalLayout(**{**lay.__dict__, "little_endian": little, "shift": 0 if little else 64 - lay.length})
    # The first 100,000 frames tell a byte order as well as all of them.
    values, data = values[:SWAP_CHECK_FRAMES], data[:SWAP_CHECK_FRAMES]
    other = physical(raw_values(data, swapped), swapped)
    rough = float(np.median(np.abs(np.diff(values))))
    smooth = float(np.median(np.abs(np.diff(other))))
    return rough > ROUGHER * max(smooth, lay.resolution)


# ---------------------------------------------------------------- DBC files


def load_dbcs(paths: Sequence[Path | str]) -> list[Any]:
    """Parse DBC files with cantools; one clear error naming the file when one does not."""
    cantools = need("can", "cantools")
    out = []
    for p in paths:
        path = Path(p)
        if not path.is_file():
            raise SuspscanError(f"--dbc {path}: no such file")
        try:
            out.append(cantools.database.load_file(str(path), database_format="dbc", strict=False))
        except Exception as err:  # noqa: BLE001 - cantools raises many types on a bad DBC
            raise SuspscanError(f"{path}: not a readable DBC file ({reason(err)}); give the log's .dbc") from err
    return out


@dataclass(frozen=True)
class DbcSignal:
    """One signal of a DBC message: ``MESSAGE.SIGNAL`` as a selector names it."""

    message: Any
    layout: SignalLayout

    @property
    def name(self) -> str:
        return f"{self.message.name}.{self.layout.name}"


def dbc_signals(databases: Sequence[Any]) -> dict[str, DbcSignal]:
    """Every signal of the DBCs by ``MESSAGE.SIGNAL``; a name in two DBCs keeps the first."""
    out: dict[str, DbcSignal] = {}
    for db in databases:
        for message in db.messages:
            for signal in message.signals:
                try:
                    lay = layout(signal)
                except SuspscanError:
                    continue  # listed nowhere: a signal suspscan cannot read is not offered
                out.setdefault(f"{message.name}.{signal.name}", DbcSignal(message, lay))
    return out


def frame_key(can_id: int, extended: bool) -> int:
    """One integer per identifier: bit 31 marks a 29-bit one, as in SocketCAN."""
    return int(can_id) | (1 << 31 if extended else 0)


def keys(frames: Frames) -> np.ndarray:
    """Each frame's :func:`frame_key`, as int64."""
    out = frames.can_id.astype(np.int64)
    if frames.extended.any():  # most logs are of 11-bit identifiers alone: no second array
        out[frames.extended] |= 1 << 31
    return out


def id_text(key: int) -> str:
    """``0x123`` or ``0x18FF0001x`` (29-bit), as ASC files write identifiers."""
    return f"0x{key & 0x1FFFFFFF:X}" + ("x" if key >> 31 else "")
