from __future__ import annotations

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import copy_db

import mocapdb
from mocapdb.cli import main
from mocapdb.errors import CodebookError
from mocapdb.kernels.features import Representation, features
from mocapdb.kernels.tsvq import encode_greedy
from mocapdb.pipeline.codebooks import FitParams, fit_codebooks, load_tree
from mocapdb.pipeline.encode import encode_clips
from mocapdb.pipeline.frames import Layouts, load_frames

DEPTH = 8
TRAIN = "SELECT clip_id FROM clips WHERE corpus = 'hdm05' AND subject IN ('bd', 'bk', 'dg')"


@pytest.fixture(scope="module")
def encoded(real_db, tmp_path_factory):
    db = copy_db(real_db, tmp_path_factory.mktemp("encode"))
    con = mocapdb.connect(db)
    fit_codebooks(
        con, "cb", FitParams(representation="raw", depth=DEPTH, subsample=4), clips_query=TRAIN
    )
    report = encode_clips(con, "cb")
    assert report.clips == 392 and report.frames == 193_962
    yield con
    con.close()


def test_codebook_set_row(encoded):
    row = encoded.execute(
        "SELECT representation, parts, depth, subsample, len(clips), n_frames FROM codebook_sets"
    ).fetchall()
    n_train = encoded.execute(f"SELECT count(*) FROM ({TRAIN})").fetchall()[0][0]
    n_frames = encoded.execute(
        f"SELECT sum(n_frames) FROM clips WHERE clip_id IN ({TRAIN})"
    ).fetchall()[0][0]
    assert n_train == 188
    assert row == [
        ("raw", ["full", "torso", "rhand", "lhand", "rleg", "lleg"], DEPTH, 4, n_train, n_frames)
    ]
    n_nodes = encoded.execute(
        "SELECT part, count(*), max(level), list_distinct(list(len(centroid))) FROM codebooks "
        "GROUP BY part ORDER BY part"
    ).fetchall()
    dims = {"full": 59, "torso": 21, "rhand": 12, "lhand": 12, "rleg": 7, "lleg": 7}
    for part, n, top, dim in n_nodes:
        assert n == 2 ** (DEPTH + 1) - 1 and top == DEPTH and dim == [dims[part]]


def test_codes_in_range_and_complete(encoded):
    n, lo, hi = encoded.execute(
        "SELECT count(*), min(code), max(code) FROM frame_codes"
    ).fetchall()[0]
    assert n == 193_962 * 6 and lo >= 0 and hi < 2**DEPTH


def test_udf_equals_kernel_and_reloaded_tree(encoded):
    clip = "HDM_mm_squat1Reps_037_120"
    frames = load_frames(encoded, [clip])[clip]
    X, parts = features(frames, Layouts(encoded)["mm"], Representation.parse("raw"))
    tree = load_tree(encoded, "cb", "full")  # from the table rows alone
    kernel = encode_greedy(tree, X)
    stored = np.array(
        [
            r[0]
            for r in encoded.execute(
                "SELECT code FROM frame_codes WHERE clip_id = ? AND part = 'full' ORDER BY frame",
                [clip],
            ).fetchall()
        ]
    )
    assert np.array_equal(stored, kernel)
    # Through the UDF directly on frames: the raw representation is pose[4:].
    via_sql = np.array(
        [
            r[0]
            for r in encoded.execute(
                "SELECT tsvq_encode('cb', 'full', pose[4:]::FLOAT[]) FROM frames WHERE clip_id = ? "
                "ORDER BY frame",
                [clip],
            ).fetchall()
        ]
    )
    assert np.array_equal(via_sql, kernel)


def test_sql_run_length_equals_numpy(encoded):
    for clip in ("HDM_bd_depositFloorR_001_120", "09_06", "13_30"):
        codes = np.array(
            [
                r[0]
                for r in encoded.execute(
                    "SELECT code FROM frame_codes WHERE clip_id = ? AND part = 'full' ORDER BY frame",
                    [clip],
                ).fetchall()
            ],
            dtype=np.int64,
        )
        assert codes.size > 100, clip
        for level in (3, 6, DEPTH):
            c = codes >> (DEPTH - level)
            starts = np.flatnonzero(np.concatenate(([True], c[1:] != c[:-1])))
            lengths = np.diff(np.concatenate((starts, [c.size])))
            row = encoded.execute(
                "SELECT symbols, run_starts, run_lengths FROM motion_strings "
                "WHERE clip_id = ? AND level = ? AND part = 'full'",
                [clip, level],
            ).fetchall()[0]
            assert row[0] == c[starts].tolist()
            assert row[1] == (starts + 1).tolist()  # frames are 1-based
            assert row[2] == lengths.tolist()


def test_histograms_sum_to_frame_count(encoded):
    bad = encoded.execute("""
        SELECT h.clip_id, h.part, h.level FROM pose_histograms h JOIN clips c USING (clip_id)
        GROUP BY ALL HAVING sum(h.count) <> any_value(c.n_frames)
            OR abs(sum(h.freq) - 1) > 1e-9
    """).fetchall()
    assert bad == []
    levels = encoded.execute("SELECT DISTINCT level FROM pose_histograms ORDER BY 1").fetchall()
    assert [lv for (lv,) in levels] == list(range(1, DEPTH + 1))


def test_prefix_property_in_sql(encoded):
    # A level-4 histogram bin is the sum of its two level-5 children.
    bad = encoded.execute("""
        SELECT p.clip_id FROM pose_histograms p JOIN pose_histograms c
          ON c.clip_id = p.clip_id AND c.part = p.part AND c.level = p.level + 1
         AND c.code >> 1 = p.code
        WHERE p.level = 4 GROUP BY p.clip_id, p.part, p.code, p.count
        HAVING sum(c.count) <> p.count
    """).fetchall()
    assert bad == []


def test_udf_errors_name_the_codebook(encoded):
    with pytest.raises(Exception, match="codebook 'nope' does not exist"):
        encoded.execute("SELECT tsvq_encode('nope', 'full', [1.0]::FLOAT[])").fetchall()
    with pytest.raises(
        Exception, match=r"codebook 'cb' part 'full' encodes 59-d vectors, got a 3-d"
    ):
        encoded.execute("SELECT tsvq_encode('cb', 'full', [1.0, 2, 3]::FLOAT[])").fetchall()
    with pytest.raises(CodebookError, match="does not exist"):
        encode_clips(encoded, "nope")


@pytest.mark.parametrize(
    ("parts", "got"),
    [((), "''"), (("full", "torso", "full"), "'full,torso,full'"), (("nose",), "'nose'")],
)
def test_bad_parts_are_refused_before_any_work(con, parts, got):
    # The empty in-memory corpus would fail later ("no training clips"): the parts come first.
    with pytest.raises(
        CodebookError, match=rf"'parts' must be one or more distinct .*\(got {got}\)"
    ):
        fit_codebooks(con, "cb", FitParams(parts=parts, depth=2))


def test_udf_from_a_second_connection_after_the_first_closes(real_db, tmp_path):
    db = copy_db(real_db, tmp_path)
    a = mocapdb.connect(db)
    fit_codebooks(
        a,
        "small",
        FitParams(depth=3, parts=("full",), subsample=8),
        clips_query="SELECT clip_id FROM clips LIMIT 3",
    )
    b = mocapdb.connect(db)
    a.close()
    codes = b.execute(
        "SELECT tsvq_encode('small', 'full', pose[4:]::FLOAT[]) FROM frames "
        "WHERE clip_id = '02_01' LIMIT 5"
    ).fetchall()
    assert len(codes) == 5 and all(0 <= c < 8 for (c,) in codes)
    b.close()


def test_cli_fit_encode_plot(real_db, tmp_path):
    db = str(copy_db(real_db, tmp_path))
    runner = CliRunner()
    r = runner.invoke(
        main,
        [
            "codebook",
            "fit",
            "--db",
            db,
            "--codebook",
            "c2",
            "--levels",
            "5",
            "--parts",
            "full,rleg",
            "--subsample",
            "4",
            "-q",
            "--clips-query",
            "SELECT clip_id FROM clips WHERE corpus = 'cmu'",
        ],
    )
    assert r.exit_code == 0, r.output
    assert "codebook c2: 2 trees to level 5" in r.output
    r = runner.invoke(
        main,
        [
            "encode",
            "--db",
            db,
            "--codebook",
            "c2",
            "-q",
            "--clips-query",
            "SELECT clip_id FROM clips WHERE corpus = 'cmu'",
        ],
    )
    assert r.exit_code == 0, r.output
    assert "36 clips" in r.output
    out = tmp_path / "s.png"
    r = runner.invoke(
        main,
        [
            "plot",
            "strings",
            "09_06",
            "--db",
            db,
            "--codebook",
            "c2",
            "--levels",
            "1-5",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    assert out.stat().st_size > 5000 and out.read_bytes()[:4] == b"\x89PNG"
    out = tmp_path / "h.png"
    r = runner.invoke(
        main,
        [
            "plot",
            "histogram",
            "09_06",
            "--db",
            db,
            "--codebook",
            "c2",
            "--level",
            "3",
            "--out",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:4] == b"\x89PNG"
    r = runner.invoke(main, ["encode", "--db", db, "--codebook", "nope"])
    assert r.exit_code == 1 and "codebook 'nope' does not exist" in r.output
