"""Kernel objects rebuilt from their table rows: TSVQ trees and sub-clip indexes.

The pipeline and the SQL functions both need a stored tree (to encode) or index (to search).
Each kind is a :class:`Source`: how to read its stamp (which changes when it is rebuilt, and
raises when it does not exist) and how to load it, both from any DuckDB connection. The
Corpus hands the sources to :func:`mocapdb.udfs.register.register_all`, so the UDFs read
tables without importing this layer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import duckdb
import numpy as np
import pyarrow as pa

from mocapdb import sql
from mocapdb.errors import CodebookError, MocapdbError
from mocapdb.kernels.subclip import SubclipIndex
from mocapdb.kernels.tsvq import TSVQTree


@dataclass(frozen=True)
class Source:
    """``stamp(con, *key)`` and ``load(con, *key)`` of one kind of stored object."""

    stamp: Callable
    load: Callable


def load_tree(con: duckdb.DuckDBPyConnection, codebook_id: str, part: str) -> TSVQTree:
    """Rebuild a stored tree from its ``codebooks`` rows alone."""
    t = sql.bind(con).codebooks.tree_nodes(codebook_id=codebook_id, part=part)
    if t.num_rows == 0:
        raise CodebookError(f"codebook {codebook_id!r} has no part {part!r}")
    cent = t.column("centroid").combine_chunks()
    dim = len(cent[0])
    return TSVQTree.from_rows(
        t.column("level").to_numpy(),
        t.column("node").to_numpy(),
        cent.flatten().to_numpy().reshape(-1, dim),
        t.column("n_vectors").to_numpy(),
    )


def tree_stamp(con, codebook_id: str, part: str):
    stamp = sql.bind(con).codebooks.set_stamp(codebook_id=codebook_id)
    if stamp is None:
        raise CodebookError(f"codebook {codebook_id!r} does not exist (see codebook_sets)")
    return stamp


def index_rows(index: SubclipIndex) -> pa.Table:
    """The arrays of an index as (name, ints, texts) rows of ``subclip_index``."""
    names, ints, texts = [], [], []
    for name, arr in index.to_arrays().items():
        names.append(name)
        is_int = arr.dtype.kind in "iu"
        ints.append(arr.astype(np.int64) if is_int else None)
        texts.append(None if is_int else [str(x) for x in arr])
    return pa.table(
        {
            "name": names,
            "ints": pa.array(ints, pa.list_(pa.int64())),
            "texts": pa.array(texts, pa.list_(pa.string())),
        }
    )


def load_index(con, codebook_id: str, level: int) -> SubclipIndex | None:
    """The stored sub-clip index of a codebook level, or None when none was built."""
    t = sql.bind(con).retrieval.subclip_arrays(codebook_id=codebook_id, level=level)
    if t.num_rows == 0:
        return None
    arrays = {}
    for i, name in enumerate(t.column("name").to_pylist()):
        ints, texts = t.column("ints")[i], t.column("texts")[i]
        if texts.is_valid:
            arrays[name] = np.array(texts.as_py(), dtype=object)
        else:  # the values of one list, without a Python int each
            arrays[name] = ints.values.to_numpy(zero_copy_only=False).astype(np.int64)
    return SubclipIndex.from_arrays(arrays)


def index_stamp(con, codebook_id: str, level: int):
    stamp = sql.bind(con).retrieval.subclip_built_at(codebook_id=codebook_id, level=level)
    if stamp is None:
        raise MocapdbError(
            f"no sub-clip index for codebook {codebook_id!r} at level {level} "
            "(`mocapdb run` builds it, or `mocapdb subclip` once)"
        )
    return stamp


TREES = Source(tree_stamp, load_tree)
SUBCLIP_INDEXES = Source(index_stamp, load_index)
