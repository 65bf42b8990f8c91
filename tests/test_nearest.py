"""Incremental neighbour lists (kernels/nearest.py, refresh_neighbors) equal full ones."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import copy_db
from hypothesis import given, settings
from hypothesis import strategies as st

import mocapdb
from mocapdb import stored
from mocapdb.kernels.nearest import Lists, update_lists
from mocapdb.kernels.similarity import similarity_matrix
from mocapdb.kernels.subclip import SubclipIndex
from mocapdb.pipeline.codebooks import FitParams, fit_codebooks
from mocapdb.pipeline.encode import encode_clips
from mocapdb.pipeline.search import build_index, find_subclips, refresh_neighbors

LEVEL = 8
K = 5
ROWS = """SELECT clip_id, neighbor_id, rank, srp, mlm FROM neighbors
          WHERE codebook_id = 'nb' AND level = ? ORDER BY clip_id, rank"""


def reference(ids, strings, k):
    """{clip: [(neighbor, srp, mlm), ...]} from the whole matrix, as the first version of
    refresh_neighbors ranked: SRP descending, ties by clip id, never the clip itself."""
    res = similarity_matrix(strings)
    srp = res.srp.astype(float)
    np.fill_diagonal(srp, -np.inf)
    names = np.array(ids)
    n = min(k, len(ids) - 1)
    return {
        ids[i]: [(ids[j], res.srp[i, j], res.mlm[i, j]) for j in np.lexsort((names, -srp[i]))[:n]]
        for i in range(len(ids))
        if n
    }


def as_table(lists: Lists) -> dict:
    out: dict = {}
    for c, n, r, s, m in zip(
        lists.clip_id, lists.neighbor_id, lists.rank, lists.srp, lists.mlm, strict=True
    ):
        out.setdefault(str(c), []).append((int(r), str(n), float(s), float(m)))
    return {c: [x[1:] for x in sorted(v)] for c, v in out.items()}


def applied(table: dict, upd) -> dict:
    cleared = set(upd.cleared.tolist())
    return {c: v for c, v in table.items() if c not in cleared} | as_table(upd.lists)


def as_lists(table: dict) -> Lists:
    rows = [(c, n, r, s, m) for c, v in table.items() for r, (n, s, m) in enumerate(v, 1)]
    if not rows:
        return Lists.empty()
    return Lists(*(np.array(col) for col in zip(*rows, strict=True)))


# -- the kernel -----------------------------------------------------------------------------

# Few symbols: strings that end alike (t depends on the order), copies and SRP ties.
CORPUS = st.lists(st.lists(st.integers(0, 2), max_size=7), min_size=2, max_size=16)


@settings(max_examples=120, deadline=None)
@given(CORPUS, st.integers(1, 5), st.data())
def test_slices_replacements_and_removals_equal_a_full_computation(strings, k, data):
    m = len(strings)
    ids = [f"c{i:02d}" for i in range(m)]
    cuts = sorted(data.draw(st.lists(st.integers(1, m), max_size=2, unique=True))) + [m]
    table: dict = {}
    for hi in cuts:  # clips arrive in two or three slices
        table = applied(table, update_lists(ids[:hi], strings[:hi], as_lists(table), k=k))
        assert table == _ref(ids[:hi], strings[:hi], k)
    # Replaced strings: the caller drops their rows and the rows naming them.
    replaced = data.draw(st.lists(st.integers(0, m - 1), max_size=2, unique=True))
    gone = {ids[i] for i in replaced}
    table = {c: [x for x in v if x[0] not in gone] for c, v in table.items() if c not in gone}
    for i in replaced:
        strings[i] = data.draw(st.lists(st.integers(0, 2), max_size=7))
    table = applied(table, update_lists(ids, strings, as_lists(table), k=k, chunk=2))
    assert table == _ref(ids, strings, k)
    # Removed strings whose rows are still stored: the kernel drops and recomputes.
    kept = [i for i in range(m) if i not in set(data.draw(st.lists(st.integers(0, m - 1))))]
    ids, strings = [ids[i] for i in kept], [strings[i] for i in kept]
    table = applied(table, update_lists(ids, strings, as_lists(table), k=k))
    assert table == _ref(ids, strings, k)
    # Nothing changed: nothing is computed or written.
    upd = update_lists(ids, strings, as_lists(table), k=k)
    assert len(upd.lists) == 0 and upd.cleared.size == 0 and upd.fresh == 0


def _ref(ids, strings, k):
    return {
        c: [(n, float(s), float(ml)) for n, s, ml in v]
        for c, v in reference(ids, strings, k).items()
    }


def test_a_new_clip_rewrites_only_the_lists_it_enters():
    ids = ["a", "b", "c", "d", "e"]
    strings = [[1, 2, 3], [1, 2, 4], [7, 8, 9], [7, 8, 6], [5, 5, 0]]
    table = as_table(update_lists(ids, strings, Lists.empty(), k=1).lists)
    # f is a copy of a: it tops a's list; in b's it ties with a, which comes first by id;
    # e matches nothing, so its list (a, by id) stays too.
    upd = update_lists(ids + ["f"], strings + [[1, 2, 3]], as_lists(table), k=1)
    assert sorted(upd.cleared.tolist()) == ["a", "f"]
    assert (upd.fresh, upd.merged, upd.rewritten) == (1, 5, 2)
    assert applied(table, upd) == _ref(ids + ["f"], strings + [[1, 2, 3]], 1)


@pytest.mark.parametrize(
    "args, match",
    [
        ((["b", "a"], [[1], [2]]), "'ids' must be strictly increasing"),
        ((["a"], [[1], [2]]), "'ids' and 'strings' must have one entry per clip"),
    ],
)
def test_update_lists_rejects(args, match):
    with pytest.raises(ValueError, match=match):
        update_lists(*args, Lists.empty())


# -- the neighbors table on real data ---------------------------------------------------------


@pytest.fixture(scope="module")
def corpus(real_db, tmp_path_factory):
    path = copy_db(real_db, tmp_path_factory.mktemp("nearest"))
    con = mocapdb.connect(path)
    fit_codebooks(
        con,
        "nb",
        FitParams(representation="rotmat+heading+center", depth=10, parts=("full",), subsample=4),
        clips_query="SELECT clip_id FROM clips WHERE corpus = 'hdm05'",
    )
    yield con
    con.close()


def stored_rows(con, level=LEVEL):
    return con.con.execute(ROWS, [level]).fetchall()


def lists_of(rows) -> dict:
    out: dict = {}
    for r in rows:
        out.setdefault(r[0], []).append(r)
    return out


def test_clips_added_in_slices_give_the_full_rows(corpus):
    con = corpus
    ids = sorted(r[0] for r in con.con.execute("SELECT clip_id FROM clips").fetchall())
    order = np.random.default_rng(0).permutation(len(ids))
    slices = [sorted(ids[i] for i in part) for part in np.array_split(order, [300, 390])]
    for s in slices:  # 300 clips, then 90, then 2
        encode_clips(con, "nb", s, string_levels=[LEVEL], histogram_levels=[1])
        before = lists_of(stored_rows(con))
        written = refresh_neighbors(con, "nb", level=LEVEL, k=K)
        after = lists_of(stored_rows(con))
        assert set(after) == set(before) | set(s)
        # A stored list changes only where a clip of the slice enters it.
        entered = {c for c, rows in after.items() if any(r[1] in s for r in rows)}
        assert all(after[c] == before[c] for c in set(before) - entered)
        assert written == sum(len(after[c]) for c in entered | set(s))
    incremental = stored_rows(con)
    assert refresh_neighbors(con, "nb", level=LEVEL, k=K, full=True) == len(incremental)
    assert stored_rows(con) == incremental
    # And the full refresh ranks as the whole matrix does, ties by clip id.
    strings = con.con.execute(
        "SELECT clip_id, symbols FROM motion_strings WHERE codebook_id = 'nb' AND level = ? "
        "AND part = 'full' ORDER BY clip_id",
        [LEVEL],
    ).fetchall()
    ref = reference([r[0] for r in strings], [np.asarray(r[1], np.int64) for r in strings], K)
    assert [(r[0], r[1], r[3], r[4]) for r in incremental] == [
        (c, n, s, m) for c, v in ref.items() for n, s, m in v
    ]
    assert len({r[3] for r in incremental}) < len(incremental)  # ties do occur


def test_replaced_and_removed_clips_give_the_full_rows(corpus):
    con = corpus
    if not stored_rows(con):
        pytest.skip("needs the slices test's rows")
    popular = con.con.execute(
        "SELECT neighbor_id FROM neighbors WHERE codebook_id = 'nb' AND level = ? "
        "GROUP BY 1 ORDER BY count(*) DESC, 1 LIMIT 2",
        [LEVEL],
    ).fetchall()
    (x,), (z,) = popular
    # Replaced (as a re-ingest does): its string and every row naming it go, then it comes
    # back as a copy of another clip's string, which ties with that clip everywhere.
    con.con.execute("DELETE FROM neighbors WHERE clip_id = $x OR neighbor_id = $x", {"x": x})
    con.con.execute(
        """UPDATE motion_strings m SET symbols = o.symbols, run_starts = o.run_starts,
               run_lengths = o.run_lengths
           FROM motion_strings o
           WHERE o.clip_id = '09_06' AND o.codebook_id = 'nb' AND o.level = $level
             AND o.part = 'full' AND m.clip_id = $x AND m.codebook_id = 'nb'
             AND m.level = $level AND m.part = 'full'""",
        {"x": x, "level": LEVEL},
    )
    refresh_neighbors(con, "nb", level=LEVEL, k=K)
    incremental = stored_rows(con)
    refresh_neighbors(con, "nb", level=LEVEL, k=K, full=True)
    assert stored_rows(con) == incremental
    # Removed, its rows left in place: they are dropped, the lists naming it recomputed.
    con.con.execute(
        "DELETE FROM motion_strings WHERE clip_id = ? AND codebook_id = 'nb' AND level = ?",
        [z, LEVEL],
    )
    refresh_neighbors(con, "nb", level=LEVEL, k=K)
    incremental = stored_rows(con)
    assert z not in {r[0] for r in incremental} | {r[1] for r in incremental}
    refresh_neighbors(con, "nb", level=LEVEL, k=K, full=True)
    assert stored_rows(con) == incremental
    assert refresh_neighbors(con, "nb", level=LEVEL, k=K) == 0  # nothing left to do


def test_index_from_arrow_equals_a_fresh_build_and_a_refit_clears_it(corpus):
    con = corpus
    encode_clips(con, "nb", string_levels=[LEVEL], histogram_levels=[1], only_new=True)
    built = build_index(con, "nb", LEVEL)
    rows = con.con.execute(
        "SELECT clip_id, symbols, run_starts, run_lengths FROM motion_strings "
        "WHERE codebook_id = 'nb' AND level = ? AND part = 'full' ORDER BY clip_id",
        [LEVEL],
    ).fetchall()
    fresh = SubclipIndex.build({r[0]: tuple(np.asarray(x) for x in r[1:]) for r in rows})
    loaded = stored.load_index(con.con, "nb", LEVEL)
    for name, arr in fresh.to_arrays().items():
        np.testing.assert_array_equal(built.to_arrays()[name], arr)
        np.testing.assert_array_equal(loaded.to_arrays()[name], arr)
    clip = "HDM_mm_squat1Reps_037_120"
    hits = find_subclips(con, clip, frames=(20, 150), level=LEVEL, codebook_id="nb", limit=8)
    want = fresh.search(
        con.con.execute("SELECT motion_query(?, 20, 150, 'nb', ?)", [clip, LEVEL]).fetchall()[0][0],
        exclude_clip=clip,
        limit=8,
    )
    assert [(h.clip_id, h.first_frame, h.last_frame, h.length) for h in hits] == [
        (h.clip_id, h.first_frame, h.last_frame, h.length) for h in want
    ]
    refresh_neighbors(con, "nb", level=LEVEL, k=K)
    # A refit replaces the strings: the lists and the index computed from them must go, or
    # an incremental refresh would keep them.
    fit_codebooks(
        con,
        "nb",
        FitParams(representation="rotmat+heading+center", depth=4, parts=("full",), subsample=8),
        clips_query="SELECT clip_id FROM clips WHERE corpus = 'hdm05' LIMIT 5",
    )
    left = con.con.execute(
        "SELECT (SELECT count(*) FROM neighbors WHERE codebook_id = 'nb'), "
        "(SELECT count(*) FROM subclip_index WHERE codebook_id = 'nb')"
    ).fetchall()[0]
    assert left == (0, 0)
