"""Query by example: "find clips like this one" and "where does a motion like this occur".

Three rankings, one entry each:

- :func:`similar`: clips ranked by the paper's motion-string similarity (SRP or MLM) at one
  level of a codebook set, by the batched suffix-array kernel, the query as S1;
- :func:`similar_by_model`: clips ranked by the Hellinger affinity of a model's stored clip
  vectors (the improved model's pose and velocity histogram pyramids; best on HDM05, see
  ``bench/retrieve.py``); plain SQL ranks the same way with ``list_dot_product``;
- :func:`find_subclips`: corpus frame ranges sharing the longest runs of codewords with a
  query range, from one generalized suffix array per codebook level (``subclip_index``).

A query is a clip of the corpus, or an AMC file that is not in it: that file is read, turned
into features and encoded with the same stored codebook or model (and not ingested).
:func:`refresh_neighbors` and :func:`build_index` store the first and last for every clip.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pyarrow as pa

from mocapdb import stored
from mocapdb.corpus import Corpus
from mocapdb.errors import MocapdbError, ModelError
from mocapdb.ingest.amc import read_amc
from mocapdb.ingest.asf import read_asf
from mocapdb.ingest.bvh import read_bvh
from mocapdb.ingest.scan import format_of, query_skeleton
from mocapdb.kernels.features import Representation, SkeletonLayout, features
from mocapdb.kernels.nearest import Lists, update_lists
from mocapdb.kernels.similarity import similarity_many
from mocapdb.kernels.subclip import SubclipIndex, query_from_frames
from mocapdb.kernels.tsvq import encode_greedy
from mocapdb.models.registry import method as method_of
from mocapdb.pipeline.clip_store import bvh_dof_layout, layout_key
from mocapdb.pipeline.codebooks import codebook_set, load_tree, part_columns, trained_layouts
from mocapdb.pipeline.dataset import frames_dataset
from mocapdb.pipeline.rigs import rig_of_skeleton, with_rig
from mocapdb.pipeline.train import base_of, load_model, model_row

DEFAULT_LEVEL = 12
MEASURES = ("srp", "mlm")


# -- the query ---------------------------------------------------------------------------


class QueryFile(NamedTuple):
    """A motion file outside the corpus, read as the ingest would store it."""

    values: np.ndarray  # (n_frames, n_dofs), laid out as stored
    layout: SkeletonLayout
    layout_key: str  # its skeleton's pose layout, keyed as ``clip_layouts`` keys stored ones


def read_query_file(amc_path, asf_path=None) -> QueryFile:
    """An AMC or BVH file outside the corpus, an AMC's skeleton paired as the ingest pairs
    it (:func:`mocapdb.ingest.scan.query_skeleton`: ``asf_path`` where the naming rules
    find none)."""
    amc_path = Path(amc_path)
    if format_of(amc_path) == "bvh":
        return _read_bvh_query(amc_path)
    skeleton = read_asf(query_skeleton(amc_path, asf_path))
    motion = read_amc(amc_path, skeleton)
    layout = SkeletonLayout.from_skeleton(skeleton, motion.bone_order)
    return QueryFile(
        motion.values,
        with_rig(layout, rig_of_skeleton(skeleton, motion.bone_order)),
        layout_key(skeleton.dof_layout(tuple(motion.bone_order))),
    )


def _read_bvh_query(path: Path) -> QueryFile:
    skeleton, motion = read_bvh(path)
    perm, _ = skeleton.stored_layout()
    dofs = bvh_dof_layout(skeleton)
    root = skeleton.joints[0].name
    # The feature layout names the root "root", as an ASF does.
    cols = tuple(("root" if j == root else j, d, p) for j, d, p in dofs)
    order = tuple(d for j, d, _ in dofs if j == root)
    axes = tuple(
        (j, (0.0, 0.0, 0.0), "XYZ") for j in dict.fromkeys(c[0] for c in cols) if j != "root"
    )
    layout = SkeletonLayout(cols, order, axes)
    rig = rig_of_skeleton(skeleton)
    # The rig reads the file's order; the values are returned in stored order.
    rig = dataclasses.replace(rig, to_rig=np.argsort(perm))
    return QueryFile(motion.values[:, perm], with_rig(layout, rig), layout_key(dofs))


def _refuse_other_rig(
    corpus: Corpus, query, query_file: QueryFile, representations, trained, what: str
):
    """A per-bone model or codebook reads only the skeletons it was trained on: a file of
    another rig would be ranked by numbers that mean nothing (as the job skips such clips;
    the same rule as train.unreadable_clips, for a file that is not stored). ``trained``:
    its (training clips, stored pose layouts or None)."""
    if base_of(representations) == "portable":
        return
    if query_file.layout_key not in trained_layouts(corpus, *trained):
        raise ModelError(
            f"{query}: {what} was trained on other skeletons than this file's: its per-bone "
            "features cannot read it (a model trained with --representation portable, and "
            "that model's ':strings' codebook, read any rig)"
        )


def is_file_query(query) -> bool:
    return format_of(Path(str(query))) is not None or Path(str(query)).exists()


def _stored_without(corpus: Corpus, query, what: str) -> MocapdbError | None:
    """The error for a clip of the corpus that has no ``what`` to rank by (checked before a
    query is taken for a file: a BVH clip's id ends in .bvh), else None."""
    if not isinstance(query, str) or not corpus.q.corpus.clip_files(clip_ids=[query]):
        return None
    return MocapdbError(
        f"clip {query!r} has no {what} (clips of a rig it cannot read have none; see "
        "`mocapdb encode` and `mocapdb label`)"
    )


def _not_found(query) -> MocapdbError:
    return MocapdbError(f"{query!r} is neither a clip of the corpus nor an AMC or BVH file")


def string_of_file(corpus: Corpus, codebook_id: str, level: int, amc_path, asf_path=None):
    """The motion string of an AMC file outside the corpus, with a stored codebook."""
    query = read_query_file(amc_path, asf_path)
    cb = codebook_set(corpus, codebook_id)
    trained = cb["clips"], cb.get("pose_layouts")
    reps = [cb["representation"]]
    _refuse_other_rig(corpus, amc_path, query, reps, trained, f"codebook {codebook_id!r}")
    tree = load_tree(corpus, codebook_id, "full")
    try:
        rep = Representation.parse(cb["representation"])
        X, parts = features(query.values, query.layout, rep)
        X = X[:, part_columns(parts, "full")]
        if X.shape[1] != tree.dim:
            raise ValueError(f"{X.shape[1]} feature columns, the codebook encodes {tree.dim}")
    except (ValueError, IndexError) as e:
        raise MocapdbError(
            f"{amc_path}: its skeleton's layout does not fit codebook {codebook_id!r}: {e}"
        ) from e
    codes = encode_greedy(tree, X) >> (tree.depth - level)
    keep = np.concatenate(([True], codes[1:] != codes[:-1]))
    return codes[keep]


# -- motion-string similarity -------------------------------------------------------------


@dataclass(frozen=True)
class Hit:
    clip_id: str
    rank: int
    srp: float
    mlm: float
    l: int  # noqa: E741 - the paper's name: longest common run of codewords
    t: int


def default_codebook(corpus: Corpus, level: int) -> str:
    """The newest codebook set with motion strings at ``level`` (a newer one without that
    level, say fitted with --levels 8, is passed over instead of failing the query)."""
    codebook_id = corpus.q.retrieval.latest_string_codebook(level=level)
    if codebook_id is None:
        raise MocapdbError(
            f"no motion strings at level {level} yet: run `mocapdb codebook fit` and "
            "`mocapdb encode` first (or pass --codebook and --level)"
        )
    return codebook_id


def corpus_strings(corpus: Corpus, codebook_id: str, level: int):
    """(clip ids, their full-body motion strings) at one level of a codebook set."""
    t = _string_columns(corpus, codebook_id, level)
    values, sizes = _flat_lists(t.column("symbols"))
    return t.column("clip_id").to_pylist(), np.split(values, np.cumsum(sizes)[:-1])


def _string_columns(corpus: Corpus, codebook_id: str, level: int) -> pa.Table:
    t = corpus.q.retrieval.string_columns(codebook_id=codebook_id, level=level)
    if t.num_rows == 0:
        raise MocapdbError(f"codebook {codebook_id!r} has no motion strings at level {level}")
    return t


def _flat_lists(column: pa.ChunkedArray, dtype=np.int64) -> tuple[np.ndarray, np.ndarray]:
    """An Arrow list column as (every value as ``dtype``, each row's length): no Python
    object per value, where a stored corpus holds millions."""
    arr = column.combine_chunks()
    values = arr.flatten().to_numpy(zero_copy_only=False).astype(dtype, copy=False)
    return values, np.diff(arr.offsets.to_numpy())


def similar(
    corpus: Corpus,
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
    codebook_id = codebook_id or default_codebook(corpus, level)
    ids, strings = corpus_strings(corpus, codebook_id, level)
    if isinstance(query, str) and query in ids:
        q, skip = strings[ids.index(query)], query
    elif e := _stored_without(corpus, query, f"motion string of {codebook_id!r} at level {level}"):
        raise e
    elif is_file_query(query):
        q, skip = string_of_file(corpus, codebook_id, level, query, asf), None
    else:
        raise _not_found(query)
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
    corpus: Corpus,
    codebook_id: str | None = None,
    *,
    level: int = DEFAULT_LEVEL,
    k: int = 10,
    full: bool = False,
) -> int:
    """Bring the ``neighbors`` table (top ``k`` by SRP) up to date; return the rows written.

    Incremental (``kernels/nearest.py``): clips without a list get one from their row
    against all, a stored list is rewritten only when a clip without a list enters it (or it
    lost a member), and no pair of two listed clips is compared again.  This relies on every
    writer of ``motion_strings`` deleting the rows of a string it replaces and the rows
    naming it (ingest and codebook refits do).  ``full`` computes every list again; both give
    the same rows.
    """
    codebook_id = codebook_id or default_codebook(corpus, level)
    ids, strings = corpus_strings(corpus, codebook_id, level)
    old = Lists.empty() if full else _stored_lists(corpus, codebook_id, level)
    corpus.release()  # the comparison reads only what was loaded: readers may get in
    upd = update_lists(ids, strings, old, k=k)
    lists = upd.lists
    n = len(lists)
    table = pa.table(
        {
            "clip_id": lists.clip_id,
            "neighbor_id": lists.neighbor_id,
            "rank": lists.rank,
            "srp": lists.srp,
            "mlm": lists.mlm,
            "level": np.full(n, level),
            "codebook_id": np.full(n, codebook_id),
        }
    )
    key = {"codebook_id": codebook_id, "level": level}
    if full:
        with corpus.staged(staged_neighbors=table), corpus.transaction():
            corpus.q.retrieval.replace_neighbors(**key)
    elif upd.cleared.size:
        cleared = pa.table({"clip_id": upd.cleared})
        with corpus.staged(staged_neighbors=table, staged_cleared=cleared), corpus.transaction():
            corpus.q.retrieval.update_neighbors(**key)
    return n


def _stored_lists(corpus: Corpus, codebook_id: str, level: int) -> Lists:
    t = corpus.q.retrieval.neighbor_lists(codebook_id=codebook_id, level=level)
    col = {name: t.column(name).to_numpy() for name in t.column_names}
    rank = np.zeros(t.num_rows, dtype=np.int64)  # re-ranked by the kernel
    return Lists(col["clip_id"], col["neighbor_id"], rank, col["srp"], col["mlm"])


# -- a model's clip vectors ---------------------------------------------------------------


@dataclass(frozen=True)
class ModelHit:
    clip_id: str
    rank: int
    affinity: float  # Hellinger affinity in [0, 1]; 1 = identical histograms


def similar_by_model(corpus: Corpus, model: str, query, *, k: int = 10, asf=None):
    """The ``k`` corpus clips whose vectors under ``model`` are closest to ``query``'s
    (a clip id, or an AMC file outside the corpus); a clip is never its own neighbour."""
    row = model_row(corpus, model)  # the estimator is loaded only to encode a file query
    kind = method_of(row["method"])
    if not kind.has_clip_vectors:
        raise MocapdbError(
            f"model {model!r} ({row['method']}) has no clip vectors to rank by; "
            "use an improved model, or rank by motion strings (without --model)"
        )
    table = corpus.q.retrieval.clip_vectors_of(model=model)
    if not table.num_rows:
        raise MocapdbError(f"no clip vectors of model {model!r}: run `mocapdb label` first")
    ids = table.column("clip_id").to_pylist()
    # As one array, not a Python float per value (at x16: 6,664 vectors of 3,360, 3.3 s).
    values, sizes = _flat_lists(table.column("vector"), np.float32)
    if len(set(sizes.tolist())) != 1:
        raise MocapdbError(f"the clip vectors of model {model!r} differ in length: re-label")
    vectors = values.reshape(len(ids), -1)
    if query in ids:
        q, skip = vectors[ids.index(query)], query
    elif e := _stored_without(corpus, query, f"clip vector of model {model!r}"):
        raise e
    elif is_file_query(query):
        qf = read_query_file(query, asf)
        reps, trained = row["representations"], (row["training_clips"], row.get("pose_layouts"))
        _refuse_other_rig(corpus, query, qf, reps, trained, f"model {model!r}")
        one = frames_dataset([qf.values], qf.layout, row["representations"], ["query"])
        _, est = load_model(corpus, model)
        try:
            q, skip = kind.vectors(est, one)[0].astype(np.float32), None
        except (ValueError, IndexError) as e:
            raise MocapdbError(
                f"{query}: its skeleton's layout does not fit model {model!r}: {e}"
            ) from e
    else:
        raise _not_found(query)
    affinity = vectors @ q
    return [
        ModelHit(ids[i], rank, float(affinity[i]))
        for rank, i in enumerate(top_k(ids, affinity, skip, k), start=1)
    ]


# -- sub-clips ----------------------------------------------------------------------------


@dataclass(frozen=True)
class SubclipHit:
    clip_id: str
    first_frame: int
    last_frame: int
    length: int  # matched runs of codewords


def build_index(corpus: Corpus, codebook_id: str, level: int = DEFAULT_LEVEL) -> SubclipIndex:
    """Build the sub-clip index of a codebook level from ``motion_strings`` and store it."""
    t = _string_columns(corpus, codebook_id, level)
    (symbols, sizes), (starts, _), (lengths, _) = (
        _flat_lists(t.column(c)) for c in ("symbols", "run_starts", "run_lengths")
    )
    index = SubclipIndex.build_flat(
        t.column("clip_id").to_pylist(), sizes, symbols, starts, lengths
    )
    with corpus.staged(staged_index=stored.index_rows(index)), corpus.transaction():
        corpus.q.retrieval.replace_subclip_index(codebook_id=codebook_id, level=level)
    return index


def load_index(corpus: Corpus, codebook_id: str, level: int = DEFAULT_LEVEL) -> SubclipIndex:
    """The stored index of a codebook level, built (and stored) first if there is none, or
    again if clips changed since (a writer only: a reader uses what is stored)."""
    index = stored.load_index(corpus.con, codebook_id, level)
    if index is not None and not corpus.read_only:
        # After an ingest --replace, the old index still ranked the clip's old frames.
        if corpus.q.retrieval.subclip_index_stale(codebook_id=codebook_id, level=level):
            index = None
    if index is None:
        if corpus.read_only:
            stored.index_stamp(corpus.con, codebook_id, level)  # raises: none was built
        index = build_index(corpus, codebook_id, level)
    return index


def find_subclips(
    corpus: Corpus,
    query,
    *,
    frames: tuple[int, int] | None = None,
    level: int = DEFAULT_LEVEL,
    codebook_id: str | None = None,
    min_length: int = 3,
    limit: int | None = 20,
    asf=None,
) -> list[SubclipHit]:
    """Corpus ranges sharing a long run of codewords with ``query`` (a clip id, optionally
    restricted to ``frames`` = (first, last), 1-based inclusive, or an AMC file), longest
    first."""
    codebook_id = codebook_id or default_codebook(corpus, level)
    index = load_index(corpus, codebook_id, level)
    row = corpus.q.retrieval.clip_string(clip_id=str(query), codebook_id=codebook_id, level=level)
    if row:
        sym, starts, lengths = (np.asarray(x) for x in row[0])
        if frames is not None:
            n_frames = int(starts[-1] + lengths[-1] - 1)
            first, last = frames
            if not 1 <= first <= last <= n_frames:
                raise MocapdbError(
                    f"frames {first}-{last} are not a range of clip {query!r}, "
                    f"which has frames 1-{n_frames}"
                )
            sym = query_from_frames(sym, starts, lengths, first, last)
        exclude = str(query)
    elif e := _stored_without(corpus, query, f"motion string of {codebook_id!r} at level {level}"):
        raise e
    elif is_file_query(query):
        sym, exclude = string_of_file(corpus, codebook_id, level, query, asf), None
    else:
        raise _not_found(query)
    # A reader may hold an index built before clips were removed (load_index rebuilt a
    # writer's): their ranges are not answers. Such an index is searched whole, then they
    # are left out (a removed clip can hold any number of the best ranges). Looked up only
    # for a stale index: 0.2 s for 100,000 ids, where the staleness test is one count.
    gone = set()
    stale = corpus.read_only and corpus.q.retrieval.subclip_index_stale(
        codebook_id=codebook_id, level=level
    )
    if stale:
        gone = set(corpus.q.retrieval.not_stored(ids=[str(c) for c in index.clip_ids]))
    hits = index.search(
        np.asarray(sym, np.int64),
        min_length=min_length,
        exclude_clip=exclude,
        limit=None if gone else limit,
    )
    found = [
        SubclipHit(str(h.clip_id), int(h.first_frame), int(h.last_frame), int(h.length))
        for h in hits
        if str(h.clip_id) not in gone
    ]
    return found if limit is None else found[:limit]
