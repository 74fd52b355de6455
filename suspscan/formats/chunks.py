"""A log read piece by piece (issue 29): the channels of :func:`~suspscan.formats.ingest.read_log`
in slices, so that a long log can be analysed in bounded memory.

An MCAP file with a usable index is read one group of chunks at a time
(:class:`suspscan.formats.mcaplog.IndexedChunks`): memory stays bounded by a few groups
of about 8 MiB, whatever the log's length. Every other log (other formats, an MCAP file
without a usable index) is read whole by ``read_log`` and handed out in slices: the
same pieces, no memory saved.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.datatypes import Channel, Recording, Topic
from suspscan.formats import mcaplog
from suspscan.formats.ingest import check_selected, read_errors, read_log, reader_of

Piece = dict[str, Channel]
"""Every selector's channel holding one slice of its samples."""


@dataclass(frozen=True)
class LogChunks:
    """A log opened to be read piece by piece: its listing and its channels' metadata,
    as :func:`~suspscan.formats.ingest.read_log`'s :class:`~suspscan.datatypes.Recording`
    gives them, and :meth:`pieces`.

    ``channels`` holds every selector's :class:`~suspscan.datatypes.Channel` with empty
    arrays (``log_ns`` int64 [ns], ``values`` float64 as the reader gives them,
    ``header_ns`` int64 [ns] or None as the whole read has them), with its selector,
    message type, frame and unit. ``streamed`` is True where the log is read piece by
    piece (an MCAP file with a usable index), False where each :meth:`pieces` call reads
    it whole and slices it (correct, but no memory is saved).

    ``warnings`` are those known on opening. A streamed read meets some only as it goes
    (messages that do not decode, chunks that are damaged: the chunk is skipped with a
    warning, as the whole read skips it): :meth:`all_warnings`, after a complete pass,
    gives every warning of the whole read, in its order. Where the log holds no such
    damage, ``warnings`` already equals the whole read's.
    """

    path: str
    format: str
    topics: tuple[Topic, ...]
    first_ns: int  # as read_log's Recording.first_ns [ns]
    channels: dict[str, Channel]
    warnings: tuple[str, ...]
    streamed: bool
    max_samples: int  # the most samples of one channel in a piece [-]
    _source: Any = dataclasses.field(repr=False, compare=False)  # IndexedChunks or _Whole

    def pieces(self) -> Iterator[Piece]:
        """Every selector's next slice of samples, piece after piece, in the order of the
        whole read: joined per selector, a channel's pieces give exactly read_log's
        arrays. A piece holds at most ``max_samples`` samples of a channel (a streamed
        piece at most one group of chunks too); a channel may have none in a piece, and
        no piece is yielded where none has any. Each call reads the log again.

        Raises :class:`~suspscan.errors.SuspscanError` as read_log does for damage that
        only reading the messages shows (a later message without the field); an MCAP
        message index found unusable midway raises too, where the whole read would read
        the file again as a stream."""
        fmt, options = reader_of(Path(self.path), None, None, None)
        with read_errors(Path(self.path), fmt, list(self.channels), True, options):
            for piece in self._source.pieces():
                yield from self._slices(piece)

    def all_warnings(self) -> tuple[str, ...]:
        """Every warning of the whole read (read_log's, in its order), once a call of
        :meth:`pieces` has run to its end; RuntimeError before, for a streamed log."""
        if self._source.warnings is None:
            raise RuntimeError("all_warnings() is known after a complete pass of pieces()")
        return self._source.warnings

    def _slices(self, piece: Piece) -> Iterator[Piece]:
        """A source's piece in slices of at most ``max_samples``, each channel with the
        metadata of ``channels`` (a topic whose first samples are yet to come reads
        without header stamps until then)."""
        n = max((len(c.log_ns) for c in piece.values()), default=0)
        for start in range(0, n, self.max_samples):
            part = slice(start, start + self.max_samples)
            out = {}
            for sel, meta in self.channels.items():
                c = piece[sel]
                header = meta.header_ns if c.header_ns is None else c.header_ns[part]
                out[sel] = dataclasses.replace(meta, log_ns=c.log_ns[part], values=c.values[part], header_ns=header)
            yield out


class _Whole:
    """A log read whole by read_log on each pass, as one piece."""

    def __init__(self, path: Path, selectors: list[str], options: dict[str, Any], warnings: tuple[str, ...]) -> None:
        self.path = path
        self.selectors = selectors
        self.options = options
        self.warnings = warnings

    def pieces(self) -> Iterator[Piece]:
        yield read_log(self.path, self.selectors, **self.options).channels


def _empty(channel: Channel) -> Channel:
    """A channel's metadata: its arrays empty, of their types (not views that would keep a whole array)."""
    return dataclasses.replace(
        channel,
        log_ns=np.empty(0, channel.log_ns.dtype),
        values=np.empty(0, channel.values.dtype),
        header_ns=None if channel.header_ns is None else np.empty(0, channel.header_ns.dtype),
    )


def open_chunks(
    path: str | Path,
    selectors: list[str] | None,
    *,
    time_column: str | None = None,
    time_unit: str | None = None,
    dbc: list[Path] | None = None,
    max_samples: int = 1 << 18,
    workers: int | None = None,
    max_bytes: int | None = None,
) -> LogChunks:
    """Open a log to read the ``selectors`` fields piece by piece (:meth:`LogChunks.pieces`);
    the options as :func:`~suspscan.formats.ingest.read_log`'s.

    Raises the :class:`~suspscan.errors.SuspscanError` read_log raises up front (a
    missing, empty or unsupported log, a selector naming nothing in it, a topic that
    cannot be decoded). An MCAP file with a usable index is streamed: ``workers``
    threads decompress its chunks (default two), in groups of about ``max_bytes``
    decompressed [B] (default :data:`~suspscan.formats.mcaplog.GROUP_BYTES`, 8 MiB; the
    whole read's, so that its fast-path checks fall on the same messages); opening it
    decodes the groups up to every selected topic's first message (usually the first
    group), for the metadata. Any other log is read whole here, for the metadata and the
    errors, and again on each pass.
    """
    if max_samples < 1:
        raise ValueError(f"max_samples must be at least 1, not {max_samples}")
    path = Path(path)
    selectors = list(selectors or [])
    fmt, options = reader_of(path, time_column, time_unit, dbc)
    if fmt.read is mcaplog.read:
        with read_errors(path, fmt, selectors, True, options):
            indexed = mcaplog.open_chunks(path, selectors, workers=workers, group_bytes=max_bytes)
        if indexed is not None:
            head = indexed.head
            check_selected(path, selectors, head)
            return _chunks(head, True, max_samples, indexed)
    given = {"time_column": time_column, "time_unit": time_unit, "dbc": dbc}
    rec = read_log(path, selectors, **given)
    head = dataclasses.replace(rec, channels={sel: _empty(c) for sel, c in rec.channels.items()})
    return _chunks(head, False, max_samples, _Whole(path, selectors, given, rec.warnings))


def _chunks(head: Recording, streamed: bool, max_samples: int, source: Any) -> LogChunks:
    return LogChunks(
        head.path, head.format, head.topics, head.first_ns, head.channels, head.warnings, streamed, max_samples, source
    )
