from __future__ import annotations

import duckdb
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import copy_db
from factories import asf_text, write, write_clip

import mocapdb
from mocapdb.cli import main
from mocapdb.errors import MocapdbError
from mocapdb.pipeline.codebooks import FitParams, fit_codebooks
from mocapdb.pipeline.encode import encode_clips
from mocapdb.pipeline.search import read_query_file, refresh_neighbors, similar

LEVEL = 8


@pytest.fixture(scope="module")
def db(real_db, tmp_path_factory):
    path = copy_db(real_db, tmp_path_factory.mktemp("retrieval"))
    con = mocapdb.connect(path)
    fit_codebooks(
        con,
        "ret",
        FitParams(representation="rotmat+heading+center", depth=10, parts=("full",), subsample=4),
        clips_query="SELECT clip_id FROM clips WHERE corpus = 'hdm05'",
    )
    encode_clips(con, "ret", string_levels=[LEVEL, 10], histogram_levels=[2])
    refresh_neighbors(con, "ret", level=LEVEL, k=5)
    yield path, con
    con.close()


def test_neighbors_table_equals_the_udf_ranking(db):
    _, con = db
    for clip in ("HDM_mm_squat1Reps_037_120", "09_06", "131_04"):
        table = con.execute(
            "SELECT neighbor_id, srp FROM neighbors WHERE clip_id = ? AND level = ? ORDER BY rank",
            [clip, LEVEL],
        ).fetchall()
        udf = con.execute(
            """
            SELECT m.clip_id, (motion_similarity(q.symbols, m.symbols)).srp AS srp
            FROM motion_strings q JOIN motion_strings m
              ON m.codebook_id = q.codebook_id AND m.level = q.level AND m.part = q.part
            WHERE q.clip_id = $clip AND q.codebook_id = 'ret' AND q.level = $level
              AND q.part = 'full' AND m.clip_id <> q.clip_id
            ORDER BY srp DESC, m.clip_id LIMIT 5
        """,
            {"clip": clip, "level": LEVEL},
        ).fetchall()
        assert [r[0] for r in table] == [r[0] for r in udf]
        assert [r[1] for r in table] == pytest.approx([r[1] for r in udf])
        hits = similar(con, clip, k=5, level=LEVEL, codebook_id="ret")
        assert [h.clip_id for h in hits] == [r[0] for r in table]


def test_squats_find_squats(db):
    _, con = db
    hits = similar(con, "HDM_mm_squat1Reps_037_120", k=5, level=LEVEL, codebook_id="ret")
    assert sum("squat" in h.clip_id for h in hits) >= 3


def test_file_query_outside_the_corpus(db, data_dir):
    _, con = db
    # A corpus file read again as an outside file: its own clip must come first.
    hits = similar(con, data_dir / "cmu" / "amc" / "09_06.amc", k=3, level=LEVEL, codebook_id="ret")
    assert hits[0].clip_id == "09_06"
    with pytest.raises(MocapdbError, match="neither a clip of the corpus nor an AMC or BVH file"):
        similar(con, "no_such_clip", codebook_id="ret", level=LEVEL)


def test_cli_similar(db):
    path, _ = db  # the CLI's connection shares this process's open database instance
    r = CliRunner().invoke(
        main,
        [
            "similar",
            "09_06",
            "--db",
            str(path),
            "-k",
            "3",
            "--level",
            str(LEVEL),
            "--codebook",
            "ret",
        ],
    )
    assert r.exit_code == 0, r.output
    assert len(r.output.strip().split("\n")) == 5  # header, rule, 3 hits


def test_subclip_index_is_stored_and_excludes_the_query_clip(db):
    _, con = db
    from mocapdb.pipeline.search import build_index, find_subclips

    build_index(con, "ret", 10)  # copied-range recovery is tested on the kernel
    hits = find_subclips(
        con, "HDM_mm_squat1Reps_037_120", frames=(20, 150), level=10, codebook_id="ret", limit=5
    )
    assert all(h.clip_id != "HDM_mm_squat1Reps_037_120" for h in hits)
    assert all(h.first_frame <= h.last_frame for h in hits)
    stored = con.execute("SELECT count(*) FROM subclip_index WHERE codebook_id = 'ret'").fetchall()[
        0
    ][0]
    assert stored == 9


def test_subclip_search_sql_equals_python(db):
    """The SQL form (motion_query + subclip_search) gives find_subclips' answer, and it
    follows a rebuilt index."""
    _, con = db
    from mocapdb.pipeline.search import build_index, find_subclips

    build_index(con, "ret", 10)
    clip = "HDM_mm_squat1Reps_037_120"
    want = [
        (h.clip_id, h.first_frame, h.last_frame, h.length)
        for h in find_subclips(con, clip, frames=(20, 150), level=10, codebook_id="ret", limit=8)
    ]
    sql = """SELECT unnest(subclip_search('ret', 10, motion_query(?, 20, 150, 'ret', 10), ?, 8),
                           recursive := true)"""
    assert con.execute(sql, [clip, clip]).fetchall() == want
    assert len(want) == 8
    # NULL exclusion: the query clip finds itself, as its own longest match.
    top = con.execute(
        "SELECT subclip_search('ret', 10, motion_query(?, 20, 150, 'ret', 10), NULL, 1)[1]",
        [clip],
    ).fetchall()[0][0]
    assert top["clip_id"] == clip
    with pytest.raises(duckdb.Error, match="no sub-clip index for codebook 'nope'"):
        con.execute("SELECT subclip_search('nope', 10, [1, 2, 3]::UINTEGER[], NULL, 5)")


def test_cli_subclip(db, data_dir):
    path, _ = db
    r = CliRunner().invoke(
        main,
        [
            "subclip",
            str(data_dir / "cmu" / "amc" / "09_06.amc"),
            "--db",
            str(path),
            "--level",
            "10",
            "--codebook",
            "ret",
            "-k",
            "3",
            "--min-length",
            "2",
        ],
    )
    assert r.exit_code == 0, r.output
    assert "09_06" in r.output  # the file is the corpus clip 09_06: it matches itself


def test_a_replaced_clip_is_not_found_in_its_old_frames(tmp_path):
    """After `ingest --replace` (or a changed file) and its encoding, the stored sub-clip
    index still ranked the clip's old frames (ranges past its new end); a writer rebuilds
    an index whose clips changed since it was built."""
    from factories import write_clip

    from mocapdb.pipeline.ingest import ingest
    from mocapdb.pipeline.search import find_subclips

    src = tmp_path / "src"
    con = _encoded_synthetic(tmp_path, src, "cb", 6, n_frames=60)
    try:
        long_hits = find_subclips(con, "05_01", level=6, codebook_id="cb", min_length=1)
        assert max(h.last_frame for h in long_hits if h.clip_id == "05_02") > 20
        write_clip(src, "05_02", n_frames=20, seed=7)  # the file changes: a shorter take
        assert ingest(con, [src]).replaced == ["05_02"]
        encode_clips(con, "cb", string_levels=[6], histogram_levels=[1], only_new=True)
        hits = find_subclips(con, "05_01", level=6, codebook_id="cb", min_length=1)
        assert all(h.last_frame <= 20 for h in hits if h.clip_id == "05_02")
        assert not con.q.retrieval.subclip_index_stale(codebook_id="cb", level=6)
    finally:
        con.close()


def test_the_default_codebook_is_the_newest_with_strings_at_the_level(tmp_path):
    """A codebook fitted after the job's, with strings at other levels only, became the
    default of `similar` and failed it ('has no motion strings at level 12')."""
    con = _encoded_synthetic(tmp_path, tmp_path / "src", "deep", 6, n_frames=40)
    try:
        fit_codebooks(con, "shallow", FitParams(parts=("full",), depth=3, n_iter=3))
        encode_clips(con, "shallow", string_levels=[3], histogram_levels=[1])
        assert [h.clip_id for h in similar(con, "05_01", level=6, k=2)] == [
            h.clip_id for h in similar(con, "05_01", level=6, k=2, codebook_id="deep")
        ]
        assert len(similar(con, "05_01", level=3, k=2)) == 2  # the newest: shallow
        with pytest.raises(MocapdbError, match="no motion strings at level 5 yet"):
            similar(con, "05_01", level=5)
    finally:
        con.close()


def _encoded_synthetic(tmp_path, src, codebook_id, depth, n_frames):
    """Three synthetic clips ingested into a new database, a full-body codebook of ``depth``
    fitted and every clip's strings at that level; the open connection."""
    from factories import write_clip

    from mocapdb.pipeline.ingest import ingest

    for k in range(3):
        write_clip(src, f"05_0{k + 1}", n_frames=n_frames, seed=k)
    con = mocapdb.connect(tmp_path / "m.duckdb")
    assert ingest(con, [src]).ok
    fit_codebooks(con, codebook_id, FitParams(parts=("full",), depth=depth, n_iter=3))
    encode_clips(con, codebook_id, string_levels=[depth], histogram_levels=[1])
    return con


def test_a_query_file_is_paired_with_its_skeleton_as_the_ingest_pairs_it(tmp_path):
    # 07_01.amc sits beside asf/07.asf: the naming rules pair it, so --asf may only name
    # the same skeleton (the ingest refuses another one; a query read with other bones
    # would be compared as a motion its clip never is).
    amc, _ = write_clip(tmp_path / "data", "07_01", n_frames=6, seed=1)
    other = write(tmp_path / "other.asf", asf_text().replace("length 2.5", "length 9.5"))
    same = write(tmp_path / "copy.asf", asf_text(comment="a copy").replace("\n", "\r\n"))
    with pytest.raises(MocapdbError, match=r"07_01\.amc: --asf .*other\.asf is another skeleton"):
        read_query_file(amc, other)
    by_rule = read_query_file(amc)
    np.testing.assert_array_equal(read_query_file(amc, same).values, by_rule.values)
    # A file no rule pairs takes --asf, and without it says what it tried.
    loose = write(tmp_path / "loose" / "take.amc", amc.read_text())
    np.testing.assert_array_equal(read_query_file(loose, other).values, by_rule.values)
    with pytest.raises(MocapdbError, match=r"take\.amc: no skeleton found .*pass --asf"):
        read_query_file(loose)
