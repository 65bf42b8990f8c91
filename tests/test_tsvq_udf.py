"""Tests of the tsvq_encode / tsvq_encode_full SQL functions (mocapdb.udfs.tsvq_udf) and
their Arrow column adapters (mocapdb.udfs.arrow_columns): the same codes as the kernel
whatever the vector column's type or width, on the real corpus."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest
from conftest import copy_db
from hypothesis import given, settings
from hypothesis import strategies as st

import mocapdb
from mocapdb.errors import CodebookError
from mocapdb.kernels.features import Representation
from mocapdb.kernels.tsvq import _greater_side, encode_full, encode_greedy, fit_tsvq
from mocapdb.pipeline.codebooks import FitParams, fit_codebooks, load_tree, store_codebooks
from mocapdb.pipeline.encode import encode_clips
from mocapdb.pipeline.frames import iter_clip_features
from mocapdb.pipeline.ingest import ingest
from mocapdb.udfs import arrow_columns

RAW = Representation.parse("raw")
CLIP = "HDM_mm_squat1Reps_037_120"


def fit_decisions(tree, X, level=None):
    """Greedy codes as the fit decides sides (kernels.tsvq._greater_side, whole-array
    blocks): what encode_greedy computed before its descent reused buffers in 2048-row
    blocks, and the definition the stored codes must keep."""
    X = np.ascontiguousarray(X, dtype=np.float32)
    code = np.zeros(len(X), dtype=np.int64)
    xc = X - tree.centroids[0][0]
    for w, t in tree._planes[: tree.depth if level is None else level]:
        code = 2 * code + _greater_side(xc, code, w, t)
    return code


def fsl(X):
    X = np.ascontiguousarray(X, dtype=np.float32)
    return pa.FixedSizeListArray.from_arrays(pa.array(X.ravel()), X.shape[1])


def codes(con, sql, params=None):
    return np.array([r[0] for r in con.execute(sql, params).fetchall()], dtype=np.int64)


def set_row(codebook_id, n_frames):
    return {
        "codebook_id": codebook_id,
        "representation": "raw",
        "parts": ["full"],
        "depth": 13,
        "n_iter": 20,
        "subsample": 4,
        "random_state": 0,
        "clips": [],
        "clips_query": None,
        "n_frames": n_frames,
        "fit_seconds": 0.0,
    }


@pytest.fixture(scope="module")
def amc(real_db, tmp_path_factory):
    """The 392 AMC clips with a 'full'-only codebook encoded by the pipeline's statement."""
    db = copy_db(real_db, tmp_path_factory.mktemp("tsvq_udf"))
    con = mocapdb.connect(db)
    fit_codebooks(con, "deep", FitParams(parts=("full",), depth=13, subsample=4))
    encode_clips(con, "deep", string_levels=[13], histogram_levels=[1])
    yield con
    con.close()


def test_stored_codes_are_the_kernels_on_the_real_corpus(amc):
    tree = load_tree(amc, "deep", "full")
    ids, X = [], []
    for clip_id, F, _ in iter_clip_features(amc, None, RAW):
        ids.append(clip_id)
        X.append(F)
    X = np.concatenate(X)
    rows = amc.execute(
        "SELECT clip_id, list(code ORDER BY frame) FROM frame_codes "
        "WHERE codebook_id = 'deep' GROUP BY clip_id"
    ).fetchall()
    by_clip = dict(rows)
    stored = np.concatenate([np.array(by_clip[c], dtype=np.int64) for c in ids])
    kernel = encode_greedy(tree, X)
    assert len(stored) == len(X) == 193_962
    assert np.array_equal(stored, kernel)
    assert np.array_equal(kernel, fit_decisions(tree, X))
    for level in (1, 7, 12):
        assert np.array_equal(encode_greedy(tree, X, level), fit_decisions(tree, X, level))
    # Deep codes spread over the tree: a check that the comparison is not vacuous.
    assert len(np.unique(kernel)) > 2000


def test_every_vector_type_gives_the_same_codes(amc):
    tree = load_tree(amc, "deep", "full")
    X = next(iter_clip_features(amc, [CLIP], RAW))[1]
    want = encode_greedy(tree, X)
    amc.register("v", pa.table({"i": np.arange(len(X)), "vector": fsl(X)}))
    for expr in (
        "vector",  # FLOAT[59]: what the encode stage stages
        "vector::FLOAT[]",
        "vector::DOUBLE[59]",
        "vector::DOUBLE[]",
    ):
        got = codes(amc, f"SELECT tsvq_encode('deep', 'full', {expr}) FROM v ORDER BY i")
        assert np.array_equal(got, want), expr
    # Straight from the frames view: raw features are pose[4:], a DOUBLE[] list.
    for expr in ("pose[4:]", "pose[4:]::FLOAT[]", "pose[4:]::FLOAT[59]"):
        got = codes(
            amc,
            f"SELECT tsvq_encode('deep', 'full', {expr}) FROM frames "
            "WHERE clip_id = ? ORDER BY frame",
            [CLIP],
        )
        assert np.array_equal(got, want), expr
    got = codes(amc, "SELECT tsvq_encode_full('deep', 'full', vector, 9) FROM v ORDER BY i")
    assert np.array_equal(got, encode_full(tree, X, 9))
    amc.con.unregister("v")


def test_vectors_of_several_codebooks_in_one_call(amc):
    # Rows of two parts interleaved (one DuckDB vector holds both): each row gets its own
    # codebook's code. Parts of one set have different widths, so the vectors are FLOAT[].
    fit_codebooks(
        amc,
        "two",
        FitParams(parts=("full", "rleg"), depth=6, subsample=16),
        clips_query="SELECT clip_id FROM clips WHERE corpus = 'cmu'",
    )
    X, col_parts = next(iter_clip_features(amc, [CLIP], RAW))[1:]
    rleg = X[:, col_parts == "rleg"]
    n = len(X)
    vectors = pa.array([*X.tolist(), *rleg.tolist()], pa.list_(pa.float32()))
    part = ["full"] * n + ["rleg"] * n
    order = np.argsort(np.tile(np.arange(n), 2), kind="stable")  # full, rleg, full, ...
    amc.register(
        "v",
        pa.table({"i": np.arange(2 * n), "part": pa.array(part), "vector": vectors}).take(order),
    )
    got = codes(amc, "SELECT tsvq_encode('two', part, vector) FROM v ORDER BY i")
    assert np.array_equal(got[:n], encode_greedy(load_tree(amc, "two", "full"), X))
    assert np.array_equal(got[n:], encode_greedy(load_tree(amc, "two", "rleg"), rleg))
    amc.con.unregister("v")


@pytest.mark.parametrize(
    "call, match",
    [
        ("tsvq_encode('deep', 'full', [1.0, 2, 3]::FLOAT[3])", r"encodes 59-d vectors, got 3-d"),
        ("tsvq_encode('deep', 'full', [1.0, 2, 3]::FLOAT[])", r"encodes 59-d vectors, got a 3-d"),
        ("tsvq_encode('deep', 'full', 'abc')", r"'vector' must be FLOAT\[\] or FLOAT\[N\]"),
        ("tsvq_encode('deep', 'full', ['a', 'b'])", r"'vector' must be FLOAT\[\] or FLOAT\[N\]"),
        ("tsvq_encode(7, 'full', [1.0]::FLOAT[])", r"tsvq_encode: 'codebook_id' must be VARCHAR"),
        ("tsvq_encode('deep', 1, [1.0]::FLOAT[])", r"tsvq_encode: 'part' must be VARCHAR"),
        ("tsvq_encode('nope', 'full', [1.0]::FLOAT[1])", r"codebook 'nope' does not exist"),
        (
            "tsvq_encode('deep', 'full', list_value(NULL::FLOAT, " + ", ".join(["1.0"] * 58) + "))",
            r"codebook 'deep' part 'full': a vector holds a NULL value",
        ),
        ("tsvq_encode_full('deep', 'full', [1.0]::FLOAT[1], 'x')", r"'level' must be an INTEGER"),
    ],
)
def test_errors_name_the_function_or_codebook(amc, call, match):
    with pytest.raises(Exception, match=match):
        amc.execute(f"SELECT {call}").fetchall()


def test_null_vectors_give_null_codes(amc):
    rows = amc.execute(
        "SELECT tsvq_encode('deep', 'full', v) FROM (VALUES (NULL::FLOAT[59]), (NULL)) t(v)"
    ).fetchall()
    assert rows == [(None,), (None,)]


def test_other_rig_widths(data_dir, tmp_path):
    # The iClone BVH rigs: 300-d and 303-d raw vectors, each with a codebook of its width.
    con = mocapdb.connect(tmp_path / "bvh.duckdb")
    assert ingest(con, [data_dir / "bvh"]).ok
    by_width: dict[int, list] = {}
    for _, X, _ in iter_clip_features(con, None, RAW):
        by_width.setdefault(X.shape[1], []).append(X)
    assert sorted(by_width) == [300, 303]
    for dim, blocks in by_width.items():
        X = np.concatenate(blocks)
        tree = fit_tsvq(X, 13, subsample=4, random_state=0)
        store_codebooks(con, set_row(f"w{dim}", len(X)), {"full": tree})
        con.register("v", pa.table({"i": np.arange(len(X)), "vector": fsl(X)}))
        got = codes(con, f"SELECT tsvq_encode('w{dim}', 'full', vector) FROM v ORDER BY i")
        assert np.array_equal(got, encode_greedy(tree, X))
        assert np.array_equal(got, fit_decisions(tree, X))
        con.con.unregister("v")
    con.close()


# -- the column adapters ---------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(
    values=st.lists(st.sampled_from(["", "a", "ab", "ba", "abab", "é", None]), max_size=12),
    start=st.integers(0, 3),
    large=st.booleans(),
)
def test_constant_text_is_all_rows_equal(values, start, large):
    a = pa.array(values, pa.large_string() if large else pa.string()).slice(start)
    rows = a.to_pylist()
    want = rows[0] if rows and None not in rows and len(set(rows)) == 1 else None
    assert arrow_columns.constant_text(a) == want


@pytest.mark.parametrize("kind", ["fixed", "list", "large_list"])
def test_vectors_of_sliced_arrays(kind):
    X = np.arange(40, dtype=np.float32).reshape(10, 4)
    arr = fsl(X)
    if kind != "fixed":
        arr = arr.cast(pa.list_(pa.float32()) if kind == "list" else pa.large_list(pa.float32()))
    got = arrow_columns.vectors(pa.chunked_array([arr.slice(3, 5)]), 4, "f", "c")
    assert np.array_equal(got, X[3:8]) and got.dtype == np.float32
    if kind == "fixed":  # a FLOAT[N] column is a view on DuckDB's buffer, not a copy
        assert not got.flags.owndata
    two = pa.chunked_array([arr.slice(0, 4), arr.slice(4)])
    assert np.array_equal(arrow_columns.vectors(two, 4, "f", "c"), X)


def test_vectors_reject_a_wrong_width():
    with pytest.raises(CodebookError, match="c encodes 3-d vectors, got 4-d"):
        arrow_columns.vectors(fsl(np.zeros((2, 4))), 3, "f", "c")
