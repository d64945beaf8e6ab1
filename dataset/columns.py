"""Arrow columns of curated rows, built from numpy arrays and bytes without ``pa.array``.

``pa.array`` imports pandas on its first call (to ask whether its input is a pandas object),
about 0.3 s in every curation worker, for a library curation never uses. These builders hand
Arrow the buffers directly; the arrays are the same as ``pa.array`` makes of the same values
(no validity bitmap: curated columns have no nulls).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import pyarrow as pa

#: The largest byte length a ``binary`` or ``string`` array's 32-bit offsets can address.
_MAX_OFFSET = 2**31 - 1


def numeric(values: npt.NDArray[np.generic], dtype: npt.DTypeLike) -> pa.Array:
    """A primitive array of ``values`` (flattened) as numpy ``dtype`` (e.g. ``np.float32``)."""
    flat = np.ascontiguousarray(values, dtype=dtype).reshape(-1)
    type_ = pa.from_numpy_dtype(flat.dtype)
    return pa.Array.from_buffers(type_, flat.size, [None, pa.py_buffer(flat)])


def fixed_list(values: npt.NDArray[np.floating], width: int) -> pa.Array:
    """A ``fixed_size_list<float32>[width]`` array of the rows of ``values`` (n, width)."""
    return pa.FixedSizeListArray.from_arrays(numeric(values, np.float32), width)


def _offsets(lengths: npt.NDArray[np.int64]) -> pa.Buffer:
    offsets = np.zeros(lengths.size + 1, dtype=np.int32)
    np.cumsum(lengths, out=offsets[1:])
    return pa.py_buffer(offsets)


def binary(items: Sequence[bytes], type_: pa.DataType | None = None) -> pa.Array:
    """A ``binary`` (or, with ``type_`` ``pa.string()``, UTF-8 ``string``) array of ``items``.

    Falls back to ``pa.array`` when the bytes pass 32-bit offsets (it says so itself).
    """
    type_ = pa.binary() if type_ is None else type_
    lengths = np.fromiter((len(b) for b in items), dtype=np.int64, count=len(items))
    if int(lengths.sum()) > _MAX_OFFSET:
        return pa.array(items, type=type_)
    data = pa.py_buffer(b"".join(items))
    return pa.Array.from_buffers(type_, len(items), [None, _offsets(lengths), data])


def strings(items: Sequence[str]) -> pa.Array:
    """A ``string`` array of ``items``."""
    return binary([s.encode() for s in items], pa.string())


def repeated(value: str, n: int) -> pa.Array:
    """A ``string`` array of ``value`` ``n`` times."""
    raw = value.encode()
    lengths = np.full(n, len(raw), dtype=np.int64)
    return pa.Array.from_buffers(pa.string(), n, [None, _offsets(lengths), pa.py_buffer(raw * n)])
