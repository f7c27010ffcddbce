"""Per-world arrays of different sizes in one flat buffer, for the batch's compiled kernels.

Each world of a batch has its own map grids and route, of its own size. The kernels get them as
three arrays — ``data`` (every array's elements back to back), ``offsets (E,)`` and ``shapes (E,
ndim)`` — and :func:`view2` / :func:`view1` rebuild world ``e``'s array as a view, at no cost. This
replaces numba's typed lists, which cost ~2 s of (uncached) compilation in every new process and
cannot be pickled.

Worlds that share an array (the same map object: every world of a fixed scenario) share its
elements in the buffer. A world given a new array (a random scenario's new map) gets it appended;
when the buffer is full, the arrays still in use are packed into a new buffer of twice their size,
so an array is copied a bounded number of times on average.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["PackedArrays", "view1", "view2"]


@njit(cache=True)
def view2(data, offsets, shapes, e):
    """World ``e``'s 2-D array (a C-contiguous view into ``data``)."""
    o = offsets[e]
    rows, cols = shapes[e, 0], shapes[e, 1]
    return data[o:o + rows * cols].reshape((rows, cols))


@njit(cache=True)
def view1(data, offsets, shapes, e):
    """World ``e``'s 1-D array (a view into ``data``)."""
    o = offsets[e]
    return data[o:o + shapes[e, 0]]


class PackedArrays:
    """``num_worlds`` arrays of one dtype and ``ndim`` in one buffer.

    ``packed[e] = array`` sets world ``e``'s array (copied in: later changes to ``array`` are not
    seen; an array already packed for another world — the same object — is stored once);
    ``packed[e]`` is a view of it; :attr:`args` is the ``(data, offsets, shapes)`` triple the
    kernels take.
    """

    def __init__(self, num_worlds: int, dtype, ndim: int) -> None:
        if ndim not in (1, 2):
            raise ValueError(f"PackedArrays.ndim must be 1 or 2, got {ndim!r}")
        self.dtype = np.dtype(dtype)
        self.ndim = int(ndim)
        self.data = np.zeros(1, dtype=self.dtype)
        self.offsets = np.zeros(num_worlds, dtype=np.int64)
        self.shapes = np.zeros((num_worlds, self.ndim), dtype=np.int64)
        self._sources: list[np.ndarray | None] = [None] * num_worlds  # what each world was given
        self._end = 0  # first free element of ``data``

    @property
    def args(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.data, self.offsets, self.shapes

    def __len__(self) -> int:
        return len(self._sources)

    def __getitem__(self, e: int) -> np.ndarray:
        o, shape = int(self.offsets[e]), tuple(int(n) for n in self.shapes[e])
        return self.data[o:o + int(np.prod(shape))].reshape(shape)

    def __setitem__(self, e: int, array: np.ndarray) -> None:
        array = np.asarray(array)
        if array.ndim != self.ndim or array.dtype != self.dtype:
            raise ValueError(f"PackedArrays: world {e} needs a {self.ndim}-D {self.dtype} array, "
                             f"got {array.ndim}-D {array.dtype}")
        self._sources[e] = None
        for k, src in enumerate(self._sources):
            if src is array:  # shared with world k
                self.offsets[e] = self.offsets[k]
                self.shapes[e] = self.shapes[k]
                self._sources[e] = array
                return
        if self._end + array.size > self.data.size:
            self._repack(extra=array.size)
        self.data[self._end:self._end + array.size] = array.reshape(-1)
        self.offsets[e] = self._end
        self.shapes[e] = array.shape
        self._end += array.size
        self._sources[e] = array

    def _repack(self, extra: int) -> None:
        """A new buffer with the arrays in use packed at its start and room for twice as much."""
        unique: dict[int, tuple[np.ndarray, int]] = {}
        live = 0
        for src in self._sources:
            if src is not None and id(src) not in unique:
                unique[id(src)] = (src, live)
                live += src.size
        data = np.zeros(max(2 * (live + extra), 1), dtype=self.dtype)
        for e, src in enumerate(self._sources):
            if src is None:
                continue
            arr, off = unique[id(src)]
            data[off:off + arr.size] = arr.reshape(-1)
            self.offsets[e] = off
        self.data = data
        self._end = live
