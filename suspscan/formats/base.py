"""What the format modules exchange with the log orchestration in ``formats/__init__``."""

from __future__ import annotations

import heapq
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np

from suspscan.errors import SuspscanError
from suspscan.selectors import FieldPath

T = TypeVar("T")

Fields = dict[str, tuple[str, FieldPath]]
"""Each sensor's resolved target: (topic or CSV column, field path)."""


@dataclass(frozen=True)
class Targets:
    """The accelerometer fields found in a log, for ``inject``.

    ``first_ns`` is the log time of the log's first message (the zero of every time in
    suspscan); ``series`` maps a sensor to its (log times [ns], values) in log order;
    ``fields`` maps it to the (topic or column, field path) its selector resolved to;
    ``encoding`` is the message encoding of the targets, used for a new label topic.
    """

    first_ns: int
    series: dict[str, tuple[np.ndarray, np.ndarray]]
    fields: Fields
    encoding: str = "cdr"


class LogError(SuspscanError):
    """A log that a reader library could not read: damaged, truncated or not that format."""


def reason(err: BaseException) -> str:
    """An exception as a short reason; never empty."""
    text = str(err).strip().splitlines()[0] if str(err).strip() else ""
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


@contextmanager
def library_call(path: Path | str, what: str) -> Iterator[None]:
    """The boundary around a call into a reader library (rosbags, mcap, zstandard, lz4,
    sqlite3, csv): whatever it raises becomes one :class:`LogError` naming the file.

    Only library calls go inside; an error in suspscan's own code is a bug and must not
    be hidden here.
    """
    try:
        yield
    except SuspscanError:
        raise
    except Exception as err:  # noqa: BLE001 - these libraries raise many types on bad bytes
        raise LogError(f"{path}: {what} ({reason(err)})") from err


def guarded(items: Iterable[T], path: Path | str, what: str) -> Iterator[T]:
    """Iterate a library's generator (``reader.messages()``) inside :func:`library_call`."""
    it = iter(items)
    while True:
        with library_call(path, what):
            try:
                item = next(it)
            except StopIteration:
                return
        yield item


def labels_due(
    events: list[tuple[int, tuple[bool, bool]]], until_ns: int | None
) -> Iterator[tuple[int, tuple[bool, bool]]]:
    """Pop the fault-label events at or before ``until_ns`` (all with None) off the front
    of ``events``, so that the writers interleave them with the messages in time order."""
    while events and (until_ns is None or events[0][0] <= until_ns):
        yield events.pop(0)


def received(receive_ns: dict[str, np.ndarray], keys: Sequence[str]) -> Iterator[tuple[int, int, int]]:
    """(log time [ns], stream, sample) of every message that arrived, in the order a
    logger writes them (by log time): the streams are the channel ``keys`` in order, each
    with its log times ``receive_ns[key]`` (non-decreasing; -1 where lost)."""
    streams = []
    for i, key in enumerate(keys):
        times = receive_ns[key]
        kept = np.flatnonzero(times >= 0)
        streams.append(zip(times[kept].tolist(), [i] * len(kept), kept.tolist(), strict=True))
    return heapq.merge(*streams)


def advance(messages: Iterator[T], done: int, sample: int) -> T:
    """The message of ``sample`` from ``messages``, of which ``done`` were taken: the
    lost ones between are skipped."""
    for _ in range(sample - done):
        next(messages)
    return next(messages)
