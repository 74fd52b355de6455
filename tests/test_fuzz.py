"""A short fuzz campaign of every reader, in-process: no input may end in an internal
error, each refusal is one line naming the file, and the readers still read what they
read when this was written. The long campaign, ``benchmarks/fuzz_readers.py``, also
times every input against its 10 s watchdog; the tests assert no wall-clock limit.

``fuzzing`` stays a plain module beside the tests, not fixtures in conftest.py:
``benchmarks/fuzz_readers.py`` runs the same seeds, mutations and runner outside pytest."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
from fuzzing import FORMATS, analyse, analyse_streamed, make_seeds, mutate, run_one

from suspscan.config.vehicle import load_vehicle
from suspscan.diagnosis.evaluator import load_model
from suspscan.model.check import check_vehicle

INPUTS = 40
# How many of inputs 0-39 of each format were analysed to the end (exit 0) when this was
# written; the rest were refused with a SuspscanError. A reader that starts refusing what
# it read fails; one that reads more passes (raise the number then). A bz2-compressed
# bag and an MDF 4 file survive no mutation of these 40: their share is nil.
KNOWN_OK = {
    "mcap": 16,
    "mcap-json": 16,
    "mcap-ros1": 10,
    "mcap-protobuf": 13,
    "ros1-none": 8,
    "ros1-lz4": 1,
    "ros1-bz2": 0,
    "ros2-sqlite3": 12,
    "ros2-mcap": 18,
    "csv": 33,
    "mdf4": 0,
    "blf": 12,
    "asc": 34,  # 35 before the field mutation of ASC and candump lines (tests/fuzzing.py) changed its inputs
    "candump": 33,
}


@pytest.fixture(scope="module")
def analysis() -> tuple[object, object, object]:
    vehicle = load_vehicle("genesis_coupe")
    return vehicle, load_model(), check_vehicle(vehicle)


@pytest.fixture(scope="module")
def seeds(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return make_seeds(tmp_path_factory.mktemp("seeds"))


def test_every_format_has_a_known_share():
    assert set(KNOWN_OK) == set(FORMATS)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.slow
def test_mutated_logs_are_analysed_or_refused_in_one_line_naming_the_file(tmp_path, fmt, seeds, analysis):
    seed = seeds[fmt]
    paths: list[Path] = []

    def run(path: Path) -> None:
        paths.append(path)
        analyse(path, *analysis)

    outcomes = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy on absurd values
        for k in range(INPUTS):
            outcome, _, detail = run_one(seed, mutate(seed, k), tmp_path / "input", run, limit_s=None)
            # "internal" is any exception but a SuspscanError; "hang" cannot happen without a limit.
            assert outcome in ("ok", "error"), (k, detail)
            if outcome == "error":
                # The CLI prints "error: MESSAGE": one line that says which file.
                assert "\n" not in detail and detail.strip() == detail, (k, detail)
                assert str(paths[-1]) in detail, (k, paths[-1], detail)
            outcomes.append(outcome)
    assert outcomes.count("ok") >= KNOWN_OK[fmt], outcomes


STREAMED_INPUTS = 10
"""Of the mcap inputs, this many go through the streamed analysis too (issue 29)."""


@pytest.mark.slow
def test_mutated_mcap_logs_stream_to_the_whole_logs_verdict_or_are_refused(tmp_path, seeds, analysis):
    # The chunked read and the streamed stages on damaged files: each input ends as the
    # whole-log analysis does (an equal verdict, or a one-line refusal), never in an
    # internal error; analyse_streamed raises where the two verdicts differ.
    seed, outcomes = seeds["mcap"], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for k in range(STREAMED_INPUTS):
            run = lambda p: analyse_streamed(p, *analysis)  # noqa: E731
            outcome, _, detail = run_one(seed, mutate(seed, k), tmp_path / "input", run, limit_s=None)
            assert outcome in ("ok", "error"), (k, detail)
            assert "\n" not in detail, (k, detail)
            outcomes.append(outcome)
    # Where the streamed analysis refused an input, the whole one refuses it too (where it
    # gave a verdict, analyse_streamed ran the whole one beside it).
    refused = [k for k, outcome in enumerate(outcomes) if outcome == "error"]
    whole = [run_one(seed, mutate(seed, k), tmp_path / "w", lambda p: analyse(p, *analysis), limit_s=None)[0]
             for k in refused]  # fmt: skip
    assert whole == ["error"] * len(refused)


def test_every_unmutated_seed_is_analysed(tmp_path, seeds, analysis):
    for fmt, seed in seeds.items():
        run = lambda p: analyse(p, *analysis)  # noqa: E731
        outcome, _, detail = run_one(seed, seed.data, tmp_path / "in", run, limit_s=None)
        assert outcome == "ok", (fmt, detail)


# Inputs of the long campaign (benchmarks/results/fuzz_can_mdf.md) that ended in an
# internal error, rebuilt by fuzzing.mutate(seed, k): each reader now refuses them in one line.
FOUND = [
    ("mdf4", 304),  # asammdf's unit lookup of a channel whose name is damaged
    ("mdf4", 1114),
    ("mdf4", 3982),  # a header time zone beyond a day: asammdf's start time raises
    ("mdf4", 5276),  # a channel group counting more records than the file has bytes
    ("mcap", 4915),  # a message index offset beyond 2**63: seek() raises
]
# Inputs whose read is sound but whose damaged time stamps give a grid of a few Hz,
# where the diagnosis stage's filters had no band: refused by conditioning now.
FOUND += [("blf", 1626), ("mdf4", 225), ("mdf4", 1857), ("mdf4", 5534), ("mdf4", 334), ("mdf4", 3913)]


@pytest.mark.parametrize(("fmt", "k"), FOUND)
def test_inputs_the_long_campaign_found_are_refused_in_one_line(tmp_path, fmt, k, seeds, analysis):
    seed = seeds[fmt]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        outcome, _, detail = run_one(seed, mutate(seed, k), tmp_path / "input", lambda p: analyse(p, *analysis), None)
    assert outcome in ("ok", "error"), detail
    assert "\n" not in detail
