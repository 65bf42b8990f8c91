"""SQL functions over TSVQ codebooks stored in the ``codebooks`` table.

    tsvq_encode(codebook_id VARCHAR, part VARCHAR, vector FLOAT[N] | FLOAT[]) -> UINTEGER
        deepest greedy code (log-time descent)
    tsvq_encode_full(codebook_id, part, vector, level INTEGER) -> UINTEGER
        the nearest codeword of that level (exhaustive search, the paper's choice)

``N`` is the codebook's dimension; DOUBLE (or integer) vectors are rounded to FLOAT first, as
a cast would. Arrow UDFs: each call gets a whole vector of up to 2048 rows and encodes it with
one numpy kernel call per (codebook, part). A ``FLOAT[N]`` column (what the encode stage
stages) reaches the kernel without a copy; a ``FLOAT[]`` one costs its offsets check and
DuckDB's list export (``bench/encode.py`` measures both). Trees are read once per connection
through a cursor of their own and cached; a refit under the same id is seen through its
created_at stamp. DuckDB keeps only an exception's text, so every message names the codebook
and part. The trees come from the ``tree`` loader given at registration
(``stamp(con, codebook_id, part)``, ``load(con, codebook_id, part)``).
"""

from __future__ import annotations

import time
import weakref

import duckdb
import numpy as np
import pyarrow as pa

from mocapdb import sql
from mocapdb.errors import CodebookError, MocapdbError
from mocapdb.kernels.tsvq import encode_full, encode_greedy

from . import arrow_columns as columns
from .catalog import udf

# Every live cache, so that storing a codebook can drop stale trees at once (weak: a
# connection's cache goes when its functions do).
_CACHES: weakref.WeakSet = weakref.WeakSet()
# A tree found in the cache is trusted for this long before its set's created_at is checked
# again: the check is a query, too dear to run for every 2048-row vector. Refits through
# this process invalidate at once (see `invalidate`); this bounds what another process's
# refit can go unseen.
_RECHECK_SECONDS = 2.0


def invalidate(codebook_id: str) -> None:
    """Forget cached trees of ``codebook_id`` (called when a set is stored)."""
    for cache in list(_CACHES):
        cache.entries = {k: v for k, v in cache.entries.items() if k[0] != codebook_id}


class StampedCache:
    """Objects read from tables through one connection by key, reloaded when the source's
    stamp changes (a refitted codebook, a rebuilt index)."""

    def __init__(self, con, source):
        self.cursor = con.cursor()
        self.source = source
        self.path = sql.bind(con).database.database_path() or None
        # key, e.g. (codebook_id, part) -> (stamp, checked at (monotonic s), value)
        self.entries: dict[tuple, tuple[object, float, object]] = {}
        _CACHES.add(self)

    def _reader(self):
        """A live connection to the database: the registering connection may have been
        closed while another connection of this process still uses the function."""
        try:
            sql.bind(self.cursor).database.ping()
        except (duckdb.ConnectionException, MocapdbError):
            if self.path is None:
                raise
            self.cursor = duckdb.connect(self.path)
        return self.cursor

    def get(self, *key):
        """The object under ``key``, kept while its stamp (which raises for a missing
        source) stays the same, checked at most every ``_RECHECK_SECONDS``."""
        hit = self.entries.get(key)
        now = time.monotonic()
        if hit is not None and now - hit[1] < _RECHECK_SECONDS:
            return hit[2]
        reader = self._reader()
        stamp = self.source.stamp(reader, *key)
        if hit is None or hit[0] != stamp:
            hit = (stamp, now, self.source.load(reader, *key))
        self.entries[key] = (hit[0], now, hit[2])
        return hit[2]


def _encode(cache, fn_name, codebook_ids, parts, vectors, fn):
    ids = columns.text(codebook_ids, fn_name, "codebook_id")
    prt = columns.text(parts, fn_name, "part")
    out = np.empty(len(ids), np.uint32)
    for cb, part, rows in columns.key_groups(ids, prt):
        tree = cache.get(cb, part)
        sel = vectors if rows is None else columns.one_chunk(vectors).take(pa.array(rows))
        X = columns.vectors(sel, tree.dim, fn_name, f"codebook {cb!r} part {part!r}")
        if rows is None:
            out[:] = fn(tree, X)
        else:
            out[rows] = fn(tree, X)
    return pa.array(out, pa.uint32())


# Parameters are ANY (None): see arrow_columns for why and for the checks that replace
# DuckDB's.
@udf("tsvq_encode", None, "UINTEGER", type="arrow", side_effects=False)
def make_tsvq_encode(con, loaders):
    cache = StampedCache(con, loaders["tree"])

    def tsvq_encode(codebook_ids, parts, vectors):
        return _encode(cache, "tsvq_encode", codebook_ids, parts, vectors, encode_greedy)

    return tsvq_encode


@udf("tsvq_encode_full", None, "UINTEGER", type="arrow", side_effects=False)
def make_tsvq_encode_full(con, loaders):
    cache = StampedCache(con, loaders["tree"])

    def tsvq_encode_full(codebook_ids, parts, vectors, levels):
        lv = columns.one_chunk(levels)
        if not pa.types.is_integer(lv.type):
            raise CodebookError(
                f"tsvq_encode_full: 'level' must be an INTEGER (got Arrow type {lv.type})"
            )
        lv = lv.to_numpy(zero_copy_only=False)
        if lv.size and (lv != lv[0]).any():
            raise CodebookError("tsvq_encode_full: the level must be the same for every row")
        level = int(lv[0]) if lv.size else 0
        return _encode(
            cache,
            "tsvq_encode_full",
            codebook_ids,
            parts,
            vectors,
            lambda tree, X: encode_full(tree, X, level),
        )

    return tsvq_encode_full
