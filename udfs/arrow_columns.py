"""Reading the Arrow columns DuckDB hands a vectorised UDF, with no per-row Python step.

DuckDB calls an Arrow UDF once per vector of at most 2048 rows (its compile-time vector size,
not a setting), so whatever a call costs besides its kernel is paid about 500 times per
million rows. These helpers keep that cost small on the common case, one key (codebook, part)
for the whole vector and fixed-size ``FLOAT[N]`` vectors: a constant key is recognised from
the string buffers without hashing, and a ``fixed_size_list`` column is a zero-copy reshape,
where a ``FLOAT[]`` list also has its offsets checked.

The functions that use them are declared with ``ANY`` parameters (a vector's width is the
codebook's, so no one ``FLOAT[N]`` type fits every codebook, and a ``FLOAT[]`` parameter
makes DuckDB cast every ``FLOAT[N]`` to a list first): every type check is here, and every
error names the function and the argument, since DuckDB keeps only an exception's text.
"""

from __future__ import annotations

import functools

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from mocapdb.errors import CodebookError

_LISTS = (pa.types.is_list, pa.types.is_large_list, pa.types.is_fixed_size_list)


def one_chunk(arr: pa.ChunkedArray | pa.Array) -> pa.Array:
    """The column as one array; DuckDB sends one chunk, so this is normally free."""
    if isinstance(arr, pa.ChunkedArray):
        return arr.chunk(0) if arr.num_chunks == 1 else arr.combine_chunks()
    return arr


def text(arr, fn: str, arg: str) -> pa.Array:
    """A VARCHAR argument as a plain string array (ENUMs arrive dictionary-encoded)."""
    a = one_chunk(arr)
    if pa.types.is_dictionary(a.type):
        a = a.dictionary_decode()
    if not (pa.types.is_string(a.type) or pa.types.is_large_string(a.type)):
        if not pa.types.is_string_view(a.type):
            raise CodebookError(f"{fn}: '{arg}' must be VARCHAR (got Arrow type {a.type})")
        a = a.cast(pa.string())
    return a


def constant_text(a: pa.Array) -> str | None:
    """The value every row of a string array holds, or None if they differ.

    Compares the offsets and the bytes as whole buffers (two memcmp): about 2 us for 2048
    rows, where hashing them (``count_distinct``) costs 20 us and numpy row compares 25 us.
    """
    n = len(a)
    if n == 0 or a.null_count:
        return None
    dtype = np.int64 if pa.types.is_large_string(a.type) else np.int32
    _, offsets_buf, data_buf = a.buffers()
    offsets = np.frombuffer(offsets_buf, dtype, n + 1, a.offset * np.dtype(dtype).itemsize)
    start, size = int(offsets[0]), int(offsets[1] - offsets[0])
    relative = offsets if start == 0 else offsets - start
    if relative.tobytes() != _even_offsets(n, size, dtype):
        return None
    if size == 0:
        return ""  # an all-empty column may have no data buffer at all
    data = memoryview(data_buf)[start : start + n * size].tobytes()
    first = data[:size]
    return first.decode() if data == first * n else None


@functools.lru_cache(maxsize=64)
def _even_offsets(n: int, size: int, dtype) -> bytes:
    """Offsets of ``n`` strings of ``size`` bytes each, as bytes (n is 2048 but for the last
    vector of a query, so a handful of entries serve every call)."""
    return (np.arange(n + 1, dtype=dtype) * size).tobytes()


def key_groups(first: pa.Array, second: pa.Array):
    """Yield ``(a, b, rows)`` per distinct pair of two string arrays; ``rows`` is None when
    the pair is the same on every row (almost always: one codebook and part per query)."""
    a, b = constant_text(first), constant_text(second)
    if a is not None and b is not None:
        yield a, b, None
        return
    keys = pc.binary_join_element_wise(first, second, "\x1f")
    uniq, inverse = np.unique(keys.to_numpy(zero_copy_only=False), return_inverse=True)
    for i, key in enumerate(uniq):
        cb, part = key.split("\x1f", 1)
        yield cb, part, np.flatnonzero(inverse == i)


def vectors(arr, dim: int, fn: str, context: str) -> np.ndarray:
    """``(n, dim)`` float32 from a ``FLOAT[N]``/``FLOAT[]`` (or DOUBLE, integer) column.

    A ``fixed_size_list`` of float32 is returned without a copy; a list has every row's
    length checked against ``dim`` from its offsets. ``context`` (``codebook 'x' part 'y'``)
    leads the messages.
    """
    a = one_chunk(arr)
    t = a.type
    if not any(is_list(t) for is_list in _LISTS) or not (
        pa.types.is_floating(t.value_type) or pa.types.is_integer(t.value_type)
    ):
        raise CodebookError(
            f"{fn}: 'vector' must be FLOAT[] or FLOAT[N] (a list of numbers), got Arrow type {t}"
        )
    n = len(a)
    if pa.types.is_fixed_size_list(t):
        if t.list_size != dim:
            raise CodebookError(f"{context} encodes {dim}-d vectors, got {t.list_size}-d")
        first = a.offset * dim
    else:
        offsets = np.asarray(a.offsets)
        lengths = np.diff(offsets)
        if lengths.size and (lengths.min() != dim or lengths.max() != dim):
            bad = lengths[lengths != dim][0]
            raise CodebookError(f"{context} encodes {dim}-d vectors, got a {bad}-d vector")
        first = int(offsets[0]) if n else 0
    if a.null_count:  # DuckDB drops NULL rows before the call; one would misalign the slice
        raise CodebookError(f"{context}: got a NULL vector")
    # The child values of rows 0..n-1, sliced by hand: flatten() does the same through a
    # compute kernel that costs more than the rest of this function.
    values = a.values.slice(first, n * dim)
    if values.null_count:
        raise CodebookError(f"{context}: a vector holds a NULL value")
    flat = values.to_numpy(zero_copy_only=False)
    return flat.astype(np.float32, copy=False).reshape(-1, dim)
