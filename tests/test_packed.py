"""Per-world arrays packed in one buffer (platoon_env.util.packed): what the kernels read back is what
each world was given, through sharing, repacking and pickling."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from platoon_env.util.packed import PackedArrays, view1, view2


def _check(packed: PackedArrays, given: list) -> None:
    data, offsets, shapes = packed.args
    for e, arr in enumerate(given):
        if arr is None:
            continue
        np.testing.assert_array_equal(packed[e], arr)
        kernel_view = view2(data, offsets, shapes, e) if arr.ndim == 2 else view1(data, offsets, shapes, e)
        np.testing.assert_array_equal(kernel_view, arr)
        assert kernel_view.flags.c_contiguous


def test_random_replacements_read_back_exactly():
    rng = np.random.default_rng(3)
    n = 6
    packed = PackedArrays(n, np.uint8, 2)
    given: list = [None] * n
    pool = [rng.integers(0, 255, size=(int(rng.integers(1, 40)), int(rng.integers(1, 40))), dtype=np.uint8)
            for _ in range(5)]
    for _ in range(300):
        e = int(rng.integers(n))
        # half the time an array another world holds (shared), else a new one
        arr = pool[int(rng.integers(len(pool)))] if rng.random() < 0.5 else \
            rng.integers(0, 255, size=(int(rng.integers(1, 60)), int(rng.integers(1, 60))), dtype=np.uint8)
        packed[e] = arr
        given[e] = arr
        _check(packed, given)
    # the buffer stays within a constant factor of the distinct arrays in use
    live = sum(a.size for a in {id(a): a for a in given if a is not None}.values())
    assert packed.data.size <= 4 * live + 2 * 60 * 60


def test_shared_array_is_stored_once():
    grid = np.arange(12, dtype=np.uint8).reshape(3, 4)
    packed = PackedArrays(64, np.uint8, 2)
    for e in range(64):
        packed[e] = grid
    assert np.all(packed.offsets == packed.offsets[0])
    assert packed.data.size < 64 * grid.size
    _check(packed, [grid] * 64)


def test_one_dimensional_and_pickle():
    packed = PackedArrays(3, np.int64, 1)
    given = [np.arange(5), np.arange(2) + 7, np.array([], dtype=np.int64)]
    for e, a in enumerate(given):
        packed[e] = a
    copy = pickle.loads(pickle.dumps(packed))
    _check(copy, given)
    copy[1] = np.arange(9)  # the copy grows on its own
    _check(packed, given)


def test_wrong_dtype_or_rank_is_refused_without_changing_anything():
    packed = PackedArrays(2, np.uint8, 2)
    grid = np.ones((2, 2), dtype=np.uint8)
    packed[0] = grid
    before = packed.data.copy()
    with pytest.raises(ValueError, match="world 1 needs a 2-D uint8 array, got 2-D float64"):
        packed[1] = np.ones((2, 2))
    with pytest.raises(ValueError, match="got 1-D uint8"):
        packed[1] = np.ones(3, dtype=np.uint8)
    np.testing.assert_array_equal(packed.data, before)
    _check(packed, [grid, None])
