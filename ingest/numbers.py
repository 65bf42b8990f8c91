"""Decimal number parsing for whitespace-separated text held in a uint8 array.

Arrow's string-to-double cast is a correctly rounded C++ parser (fast_float) that runs over a
whole array at once, about 3x faster than ``np.fromstring``. The tokens are handed to it without
copying, as a string array over the text itself. Arrow string arrays are contiguous (value i
ends where value i+1 starts), so each value also holds the whitespace before its number:

* :func:`parse_floats` (any layout) lets value i span from the end of token i-1 to the end of
  token i and left-trims the whitespace with Arrow, which copies every value once;
* :func:`parse_fields` (text split at single separator bytes, as an AMC body is) instead turns
  each number's one separator byte into a leading zero, ``" 12.5"`` -> ``"012.5"`` and
  ``" -12.5"`` -> ``"-012.5"``: same number, no trim, no copy.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

_ZERO, _MINUS = ord("0"), ord("-")

# The largest magnitude a pose value (degrees, or length units) may have. Finite but huge
# values (1e308) used to ingest and then overflow the float32 features and the viewer's
# frame bounds; a billion degrees or length units is far beyond any capture.
MAX_ABS_VALUE = 1e9


def usable(values: np.ndarray) -> np.ndarray:
    """Elementwise: finite and at most :data:`MAX_ABS_VALUE` in magnitude (NaN: False)."""
    return np.abs(values) <= MAX_ABS_VALUE


def parse_floats(text: np.ndarray, ends: np.ndarray) -> np.ndarray | None:
    """Parse the numbers of ``text`` that end at ``ends``.

    Parameters
    ----------
    text : (n_bytes,) uint8
        Only whitespace (bytes <= 32) may stand between the numbers.
    ends : (n_numbers,) int
        End offset (exclusive) of each number, increasing.

    Returns
    -------
    (n_numbers,) float64, or None when some token is not a number (the caller finds and
    reports it: this function has no file or line to name).
    """
    if ends.size == 0:
        return np.empty(0, np.float64)
    strings = _strings(text, np.concatenate(([0], ends)))
    try:
        return pc.cast(pc.ascii_ltrim_whitespace(strings), pa.float64()).to_numpy()
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None


def parse_fields(
    text: np.ndarray, seps: np.ndarray, numeric: np.ndarray, heads: np.ndarray | None = None
) -> np.ndarray | None:
    """Parse the fields of ``text`` between consecutive separator bytes; overwrites ``text``.

    Field k is ``text[seps[k] + 1 : seps[k + 1]]``. Only the fields flagged in ``numeric`` are
    parsed, each exactly as :func:`parse_floats` would parse it, as long as it has the plain
    form ``[-]digit...``. Anything else (an empty field, ``+1``, ``.5``, ``-.5``, ``nan``, a
    word) makes the whole call return None, and the caller falls back to
    :func:`parse_floats`: a leading zero is only harmless in front of a digit (``"0" + ".e5"``
    would parse where ``".e5"`` does not).

    Parameters
    ----------
    text : (n_bytes,) uint8
        The separator bytes before numeric fields (and bytes just after a ``-`` sign) are
        overwritten; ``text[seps[-1] + 1]`` must exist.
    seps : (n_fields + 1,) int
        Increasing positions of separator bytes.
    numeric : (n_fields,) bool
    heads : (n_fields,) uint8, optional
        ``text[seps[:-1] + 1]``, the first byte of every field, when the caller has it.

    Returns
    -------
    (n_fields,) float64 (garbage where ``numeric`` is False), or None.
    """
    at = seps[:-1]
    if heads is None:
        heads = text[1:][at]
    minus = heads == _MINUS
    plain = minus | (heads - _ZERO < 10)  # uint8 arithmetic: bytes below '0' wrap to >= 10
    if not np.all(plain >= numeric):  # plain wherever numeric
        return None
    signed = np.compress(minus & numeric, at)  # (4x faster than at[mask] here)
    if not np.all(text[2:][signed] - _ZERO < 10):  # a digit after every sign
        return None
    # " 12.5" -> "012.5" and " -12.5" -> "-012.5". Every separator is overwritten, which is
    # cheaper than picking the numeric ones; the other fields are null, so never read.
    text[at] = _ZERO
    text[signed] = _MINUS
    text[1:][signed] = _ZERO
    valid = np.packbits(numeric, bitorder="little")
    strings = _strings(text, seps, valid)
    try:
        parsed = pc.cast(strings, pa.float64())
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None
    # The data buffer as is, zero copy (to_numpy would copy to turn nulls into NaN).
    return np.frombuffer(parsed.buffers()[1], np.float64, count=at.size)


def _strings(text: np.ndarray, offsets: np.ndarray, valid: np.ndarray | None = None) -> pa.Array:
    """An Arrow string array over ``text`` without copying it: value i is
    ``text[offsets[i]:offsets[i + 1]]``, null where the ``valid`` bitmap has a zero bit.

    int64 offsets make a large_string array as they are (its cast is as fast); others become
    int32 unless the text is too long for them."""
    large = offsets.dtype == np.int64 or text.size >= 2**31 - 1
    offsets = np.ascontiguousarray(offsets, np.int64 if large else np.int32)
    kind = pa.LargeStringArray if large else pa.StringArray
    return kind.from_buffers(
        offsets.size - 1,
        pa.py_buffer(offsets),
        pa.py_buffer(text),
        None if valid is None else pa.py_buffer(valid),
    )
