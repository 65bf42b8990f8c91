"""Query by example: clips ranked by motion-string similarity, and the neighbours table.

Strings come from ``motion_strings`` (the full-body codebook of a set, one level); a query is
a clip of the corpus or an AMC file that is not in it, which is then read, turned into
features and encoded with the same stored codebook (and not ingested). Ranking uses the
paper's SRP (or MLM) with the query as S1, computed by the batched suffix-array kernel.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import duckdb
import numpy as np
import pyarrow as pa

from mocapdb import sqlfiles
from mocapdb.codebooks import codebook_set, load_tree, part_columns
from mocapdb.db import staged, transaction
from mocapdb.errors import MocapdbError
from mocapdb.udfs.features import Representation, SkeletonLayout, features
from mocapdb.udfs.similarity import similarity_many, similarity_matrix
from mocapdb.udfs.tsvq import encode_greedy

DEFAULT_LEVEL = 12
MEASURES = ("srp", "mlm")


@dataclass(frozen=True)
class Hit:
    clip_id: str
    rank: int
    srp: float
    mlm: float
    l: int  # noqa: E741 - the paper's name: longest common run of codewords
    t: int


def default_codebook(con) -> str:
    rows = sqlfiles.run(con, "retrieval.sql", "latest_string_codebook")
    if not rows:
        raise MocapdbError(
            "no motion strings yet: run `mocapdb codebook fit` and `mocapdb encode` first"
        )
    return rows[0][0]


def corpus_strings(con, codebook_id: str, level: int) -> tuple[list[str], list[np.ndarray]]:
    rows = sqlfiles.run(
        con, "retrieval.sql", "strings_at", {"codebook_id": codebook_id, "level": level}
    )
    if not rows:
        raise MocapdbError(f"codebook {codebook_id!r} has no motion strings at level {level}")
    return [r[0] for r in rows], [np.asarray(r[1], np.int64) for r in rows]


def read_query_file(amc_path, asf_path=None) -> tuple[np.ndarray, SkeletonLayout]:
    """(frame values, layout) of an AMC file outside the corpus (its skeleton found as the
    ingest finds it, or ``asf_path``)."""
    from mocapdb.ingest.amc import read_amc
    from mocapdb.ingest.asf import read_asf
    from mocapdb.ingest.scan import clip_id_of, skeleton_candidates

    amc_path = Path(amc_path)
    if asf_path is None:
        _, candidates = skeleton_candidates(amc_path, clip_id_of(amc_path))
        asf_path = next((c for c in candidates if c.is_file()), None)
        if asf_path is None:
            raise MocapdbError(f"{amc_path}: no skeleton found; pass --asf")
    skeleton = read_asf(asf_path)
    motion = read_amc(amc_path, skeleton)
    return motion.values, SkeletonLayout.from_skeleton(skeleton, motion.bone_order)


def string_of_file(con, codebook_id: str, level: int, amc_path, asf_path=None) -> np.ndarray:
    values, layout = read_query_file(amc_path, asf_path)
    cb = codebook_set(con, codebook_id)
    X, parts = features(values, layout, Representation.parse(cb["representation"]))
    tree = load_tree(con, codebook_id, "full")
    codes = encode_greedy(tree, X[:, part_columns(parts, "full")]) >> (tree.depth - level)
    keep = np.concatenate(([True], codes[1:] != codes[:-1]))
    return codes[keep]


def is_file_query(query) -> bool:
    return Path(str(query)).suffix.lower() in (".amc", ".gz") or Path(str(query)).exists()


def similar(
    con: duckdb.DuckDBPyConnection,
    query,
    *,
    k: int = 10,
    level: int = DEFAULT_LEVEL,
    codebook_id: str | None = None,
    measure: str = "srp",
    asf=None,
) -> list[Hit]:
    """The ``k`` corpus clips most similar to ``query`` (a clip id, or a path to an AMC file).

    A clip of the corpus is never its own neighbour.
    """
    if measure not in MEASURES:
        raise MocapdbError(f"'measure' must be one of {', '.join(MEASURES)} (got {measure!r})")
    codebook_id = codebook_id or default_codebook(con)
    ids, strings = corpus_strings(con, codebook_id, level)
    if isinstance(query, str) and query in ids:
        q, skip = strings[ids.index(query)], query
    elif is_file_query(query):
        q, skip = string_of_file(con, codebook_id, level, query, asf), None
    else:
        raise MocapdbError(f"{query!r} is neither a clip of the corpus nor an AMC file")
    res = similarity_many(q, strings)
    return [
        Hit(ids[i], rank, float(res.srp[i]), float(res.mlm[i]), int(res.l[i]), int(res.t[i]))
        for rank, i in enumerate(top_k(ids, getattr(res, measure), skip, k), start=1)
    ]


def top_k(ids: list[str], score: np.ndarray, skip: str | None, k: int) -> list[int]:
    """Indices of the ``k`` highest scores, best first, ties by clip id, ``skip`` left out
    (a clip is never its own neighbour)."""
    order = np.lexsort((np.array(ids), -np.asarray(score)))
    return [int(i) for i in order if ids[i] != skip][:k]


def refresh_neighbors(
    con, codebook_id: str | None = None, *, level: int = DEFAULT_LEVEL, k: int = 10
) -> int:
    """Recompute the ``neighbors`` table (top ``k`` by SRP) for every clip; return rows."""
    codebook_id = codebook_id or default_codebook(con)
    ids, strings = corpus_strings(con, codebook_id, level)
    res = similarity_matrix(strings)  # every clip against every clip, one index
    srp = res.srp.astype(float)
    np.fill_diagonal(srp, -np.inf)
    rows = {
        "clip_id": [],
        "neighbor_id": [],
        "rank": [],
        "srp": [],
        "mlm": [],
        "level": [],
        "codebook_id": [],
    }
    names = np.array(ids)
    for i in range(len(ids)):
        order = np.lexsort((names, -srp[i]))[: min(k, len(ids) - 1)]
        for r, j in enumerate(order, 1):
            rows["clip_id"].append(ids[i])
            rows["neighbor_id"].append(ids[j])
            rows["rank"].append(r)
            rows["srp"].append(float(res.srp[i, j]))
            rows["mlm"].append(float(res.mlm[i, j]))
    n = len(rows["clip_id"])
    rows["level"] = [level] * n
    rows["codebook_id"] = [codebook_id] * n
    with staged(con, staged_neighbors=pa.table(rows)), transaction(con):
        sqlfiles.run(
            con, "retrieval.sql", "replace_neighbors", {"codebook_id": codebook_id, "level": level}
        )
    return n
