"""The diagnosis's faster rewrites give their library originals' values bit for bit: the
sequential test's overlap-add (scipy's oaconvolve), the rate test's rank (scipy's
rank_filter), the noise test's medians (numpy's) and the SVM decision in blocks (one
product). A scipy or numpy that changed its blocks or its order of sums would show here
first, not as a last-bit difference in a diagnosis."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.ndimage
import scipy.signal
from threadpoolctl import threadpool_limits

from suspscan.diagnosis import detectors, evaluator, sequential


@pytest.mark.parametrize("n", [0, 1, 2, 7, 64, 65, 1000, 16384, 16385, 40_000])
def test_the_overlap_add_is_scipys(n):
    rng = np.random.default_rng(n)
    x = rng.normal(size=n)
    windows = np.array([1, 5, 64, 500])
    padded = sequential._Padded(x, windows)
    for m in windows:
        if m <= n:
            g = rng.normal(size=m)
            expected = scipy.signal.oaconvolve(x, g[::-1], mode="valid")
            assert np.array_equal(padded.correlate(g), expected)


@pytest.mark.parametrize("n", [0, 1, 3, 8, 32767, 32768, 32769, 100_000])
def test_the_rank_of_the_steps_around_each_is_rank_filters(n):
    rng = np.random.default_rng(n)
    x = np.abs(np.round(rng.normal(size=n), 1))  # |steps|, with ties
    if n > 10:
        x[5] = np.inf
    for rank, size in ((3, 7), (1, 3)):
        expected = scipy.ndimage.rank_filter(x, -rank, size=size, mode="nearest")
        assert np.array_equal(detectors.largest_around(x, rank, size), expected)


@pytest.mark.parametrize("shape", [(0, 5), (1, 1), (7, 4), (300, 17), (50, 0)])
def test_the_medians_are_numpys(shape):
    a = np.abs(np.round(np.random.default_rng(1).normal(size=shape), 1))
    assert np.array_equal(detectors._median_last(a), np.median(a, axis=-1), equal_nan=True)


@pytest.mark.parametrize("n", [0, 1, 255, 256, 2047, 2048, 2049, 4096, 6145, 10_001])
def test_the_svm_decision_in_blocks_is_one_products(n):
    rbf = evaluator.load_model().classifiers[0]
    X = np.abs(np.random.default_rng(n).normal(0, 0.2, (n, 2)))
    with threadpool_limits(limits=1, user_api="blas"):
        whole = rbf._decision((np.minimum(X, rbf.upper) - rbf.mean) / rbf.scale)
        assert np.array_equal(rbf.decision_function(X), whole)
