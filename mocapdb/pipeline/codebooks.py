"""Fitting TSVQ codebooks on frames read from DuckDB, and storing them as table rows.

A codebook set is one training run: a representation (how frames become vectors), the
parts it covers ('full' = every feature column; torso / rhand / lhand / rleg / lleg = the
paper's five body parts) and one tree per part. Everything needed to encode with it again is
in ``codebook_sets`` and ``codebooks``; :func:`mocapdb.stored.load_tree` rebuilds a tree from
the rows alone.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from mocapdb import stored
from mocapdb.corpus import Corpus
from mocapdb.errors import CodebookError, MocapdbError, known_or_hint
from mocapdb.kernels.features import Representation
from mocapdb.kernels.tsvq import TSVQTree, fit_tsvq
from mocapdb.pipeline.frames import clips_from_query, iter_clip_features
from mocapdb.udfs.tsvq_udf import invalidate

PARTS = ("full", "torso", "rhand", "lhand", "rleg", "lleg")
# Deepest tree: level n has 2^n codewords, so memory doubles per level (level 20 needed
# 3.2 GB); deeper than any representation has frames to split.
MAX_DEPTH = 16
# Model names and codebook ids (a model's sets are ``<model>:<name>``) share one rule: names
# become file names, so no path separators and no leading dot or dash.
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.:+-]{0,127}")


@dataclass(frozen=True)
class FitParams:
    """How to fit a codebook set (see :func:`fit_codebooks`)."""

    representation: str = "raw"
    parts: tuple[str, ...] = PARTS
    depth: int = 13
    n_iter: int = 20
    subsample: int = 1
    random_state: int | None = 0


def check_name(name: str, what: str, error: type[MocapdbError] = CodebookError) -> str:
    """``name`` if it is a valid model name or codebook id, else ``error`` naming ``what``."""
    # fullmatch: ``$`` would let a trailing newline through.
    if not _NAME.fullmatch(name or "") or ".." in name:
        raise error(
            f"'{what}' must be 1-128 letters, digits or _ . : + - , not starting with . or - "
            f"and without '..' (got {name!r})"
        )
    return name


def string_codebook(model: str) -> str:
    """The id of the full-body string codebook ``mocapdb run`` fits for ``model``."""
    return f"{model}:strings"


def codebook_owner(corpus: Corpus, codebook_id: str) -> str | None:
    """The model a codebook set belongs to: one of its trees (``models.codebook_ids``) or
    the string codebook the job fits for it (even before it is fitted); None for a set of
    the user's own."""
    owner = corpus.q.models.codebook_owner(codebook_id=codebook_id)
    if owner is None:
        models = corpus.q.models.model_names()
        owner = next((m for m in models if string_codebook(m) == codebook_id), None)
    return owner


def part_columns(parts_of_columns: np.ndarray, part: str) -> np.ndarray:
    """Column indices of a part ('full' = all of them)."""
    if part == "full":
        return np.arange(parts_of_columns.size)
    cols = np.flatnonzero(parts_of_columns == part)
    if cols.size == 0:
        raise CodebookError(f"the representation has no columns of part {part!r}")
    return cols


def fit_codebooks(
    corpus: Corpus,
    codebook_id: str,
    params: FitParams = FitParams(),
    *,
    clips_query: str | None = None,
    clip_ids=None,
    progress=None,
) -> dict:
    """Fit one TSVQ per part on the training clips and store the set.

    Parameters
    ----------
    codebook_id : str
        Name of the set; fitting again under the same name replaces it.
    clips_query : str, optional
        SQL returning a ``clip_id`` column: the training clips (default: every clip).
    clip_ids : list of str, optional
        The training clips, given directly (overrides ``clips_query``).
    progress : callable, optional
        Called with a short text after each step.

    Returns
    -------
    dict with the codebook_sets row that was written.
    """
    rep = parse_representation(params.representation)
    if not 1 <= params.depth <= MAX_DEPTH:
        raise CodebookError(f"'depth' must be in [1, {MAX_DEPTH}] (got {params.depth})")
    # Checked before the features are read: an empty list failed only when storing, and a
    # repeated part was stored twice, which broke every later encode with the set.
    parts = params.parts
    if not parts or any(p not in PARTS for p in parts) or len(set(parts)) < len(parts):
        raise CodebookError(
            f"'parts' must be one or more distinct parts of {', '.join(PARTS)} "
            f"(got {','.join(parts)!r})"
        )
    if clip_ids is None:
        clip_ids = clips_from_query(corpus, clips_query)
    if not clip_ids:
        raise CodebookError("no training clips (is the corpus ingested? does the query match?)")

    t0 = time.perf_counter()
    X, parts_of_columns = _training_matrix(corpus, clip_ids, rep)
    if progress:
        progress(
            f"features: {X.shape[0]:,} frames x {X.shape[1]} columns "
            f"({time.perf_counter() - t0:.1f} s)"
        )
    corpus.release()  # the fit reads only ``X``: readers may open the file meanwhile
    trees = {}
    for k, part in enumerate(params.parts):
        t = time.perf_counter()
        cols = part_columns(parts_of_columns, part)
        seed = None if params.random_state is None else params.random_state + k
        trees[part] = fit_tsvq(
            np.ascontiguousarray(X[:, cols]),
            params.depth,
            n_iter=params.n_iter,
            subsample=params.subsample,
            random_state=seed,
        )
        if progress:
            progress(
                f"part {part}: {cols.size}-d tree to level {params.depth} "
                f"({time.perf_counter() - t:.1f} s)"
            )
    row = {
        "codebook_id": codebook_id,
        "representation": str(rep),
        "parts": list(params.parts),
        "depth": params.depth,
        "n_iter": params.n_iter,
        "subsample": params.subsample,
        "random_state": params.random_state,
        "clips": list(clip_ids),
        "pose_layouts": layouts_of(corpus, clip_ids),
        "clips_query": clips_query,
        "n_frames": int(X.shape[0]),
        "fit_seconds": time.perf_counter() - t0,
    }
    store_codebooks(corpus, row, trees)
    return row


def _training_matrix(corpus: Corpus, clip_ids, rep) -> tuple[np.ndarray, np.ndarray]:
    """Every training frame's features, stacked, and the part of each column."""
    blocks, parts_of_columns = [], None
    for _, X, parts in iter_clip_features(corpus, clip_ids, rep):
        if parts_of_columns is None:
            parts_of_columns = parts
        elif not np.array_equal(parts, parts_of_columns):
            raise CodebookError(
                "training clips have different feature layouts "
                "(skeletons with other DOFs cannot share a codebook)"
            )
        blocks.append(X)
    return np.concatenate(blocks), parts_of_columns


def parse_representation(name: str) -> Representation:
    """A representation by name, a bad name as a CodebookError that lists the good ones."""
    try:
        return Representation.parse(name)
    except ValueError as e:
        raise CodebookError(f"'representation': {e}") from e


def store_codebooks(corpus: Corpus, row: dict, trees: dict[str, TSVQTree]) -> None:
    """Replace the set ``row['codebook_id']`` by ``row`` and its trees, in one transaction."""
    with corpus.transaction():
        write_codebooks(corpus, row, trees)
    invalidate(row["codebook_id"])


def layouts_of(corpus: Corpus, clip_ids, layout: dict | None = None) -> list[str]:
    """The pose layouts (``clip_layouts`` keys) of the skeletons of ``clip_ids``, sorted:
    what a per-bone model or codebook fitted on them reads (stored with it as
    ``pose_layouts``)."""
    layout = dict(corpus.q.job.clip_layouts()) if layout is None else layout
    return sorted({layout[c] for c in clip_ids if c in layout})


def trained_layouts(corpus: Corpus, clip_ids, pose_layouts, layout: dict | None = None) -> set:
    """The pose layouts a per-bone model or codebook fitted on ``clip_ids`` reads: those of
    its training clips still stored, and the ``pose_layouts`` stored with it (None in a row
    from before that column), which count once those clips are removed."""
    return {*layouts_of(corpus, clip_ids, layout), *(pose_layouts or ())}


def write_codebooks(corpus: Corpus, row: dict, trees: dict[str, TSVQTree]) -> None:
    """:func:`store_codebooks` inside the caller's transaction (a model stores its sets and
    its row in one); the caller invalidates the cached trees once it has committed."""
    nodes = []
    for part, tree in trees.items():
        r = tree.to_rows()
        n = len(r["level"])
        nodes.append(
            pa.table(
                {
                    "codebook_id": pa.array([row["codebook_id"]] * n),
                    "part": pa.array([part] * n),
                    "representation": pa.array([row["representation"]] * n),
                    "level": pa.array(r["level"].astype(np.int32)),
                    "node": pa.array(r["node"].astype(np.int32)),
                    "centroid": pa.FixedSizeListArray.from_arrays(
                        pa.array(r["centroid"].ravel()), r["centroid"].shape[1]
                    ).cast(pa.list_(pa.float32())),
                    "n_vectors": pa.array(r["n_vectors"]),
                }
            )
        )
    with corpus.staged(
        staged_set=pa.Table.from_pylist([row]), staged_nodes=pa.concat_tables(nodes)
    ):
        corpus.q.codebooks.drop_set(codebook_id=row["codebook_id"])
        corpus.q.codebooks.insert_set()


def drop_codebook(corpus: Corpus, codebook_id: str) -> None:
    """Drop a codebook set of the user's own, with what was encoded with it (codes,
    strings, histograms, neighbours, sub-clip index), in one transaction. A model's sets
    are refused: the model encodes with them (they go when it is re-trained without them).
    Also the way out for a set that blocks a model name (``train`` refuses to replace a set
    it did not make)."""
    owner = codebook_owner(corpus, codebook_id)
    if owner is not None:
        raise CodebookError(
            f"codebook {codebook_id!r} belongs to model {owner!r}, which encodes with it: "
            "it is not dropped on its own"
        )
    codebook_set(corpus, codebook_id)  # a missing set: the error names the stored ones
    with corpus.transaction():
        corpus.q.codebooks.drop_set(codebook_id=codebook_id)
    invalidate(codebook_id)  # as store_codebooks and a re-trained model's dropped sets do


def codebook_set(corpus: Corpus, codebook_id: str) -> dict:
    """A codebook set's row; a missing one as a CodebookError naming the known ones."""
    row = corpus.q.codebooks.codebook_set(codebook_id=codebook_id)
    if row is None:
        known = corpus.q.codebooks.codebook_ids()
        hint = known_or_hint(known, "run `mocapdb codebook fit` first")
        raise CodebookError(f"codebook {codebook_id!r} does not exist{hint}")
    return row


def load_tree(corpus: Corpus, codebook_id: str, part: str) -> TSVQTree:
    """Rebuild a stored tree from its ``codebooks`` rows alone."""
    return stored.load_tree(corpus.con, codebook_id, part)
