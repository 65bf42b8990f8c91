"""Hostile names, paths and values: they work end to end or are refused up front, and
nothing is half-committed or lost (the reader-level probes are in test_reader_limits.py and
test_fuzz_readers.py)."""

from __future__ import annotations

import shutil
from pathlib import Path

import duckdb
import pytest
from click.testing import CliRunner
from factories import (
    SkeletonSpec,
    amc_text,
    asf_text,
    ingested_clips,
    random_frames,
    write,
    write_clip,
)

import mocapdb
from mocapdb.cli import main
from mocapdb.pipeline.ingest import ingest
from mocapdb.pipeline.label_sets import import_labels

NAMES = ["sub=ject", "a[1]?*", "100% \\ 'quoted'", "with space", "ünïcødé"]


@pytest.mark.parametrize("subject", NAMES)
def test_a_subject_may_hold_any_character(tmp_path, subject):
    asf = write(tmp_path / "skel" / f"{subject}.asf", asf_text())
    frames = random_frames(SkeletonSpec(), 6, 1)
    amc = write(tmp_path / "takes" / "take one.amc", amc_text(SkeletonSpec(), frames))
    db = tmp_path / "m.duckdb"
    con = mocapdb.connect(db)
    r = ingest(con, [amc], asf=asf)
    assert r.ok, r.failed
    con.close()
    con = mocapdb.connect(db)  # reopening works too
    rows = con.execute("SELECT DISTINCT subject FROM frames").fetchall()
    assert rows == [(subject,)]
    assert (
        con.execute("SELECT count(*) FROM frame_values").fetchall()[0][0]
        == 6 * SkeletonSpec().total_dofs()
    )
    con.close()
    r = CliRunner().invoke(main, ["query", "--db", str(db), "SELECT 1"])
    assert r.exit_code == 0, r.output


@pytest.mark.parametrize("folder", ["we[ir]d", "a*b", "sp ace's", "100%"])
def test_a_database_folder_may_hold_glob_characters(tmp_path, folder):
    data = tmp_path / "data"
    write_clip(data, "05_01", n_frames=4, seed=1)
    db = tmp_path / folder / "m[1].duckdb"
    con = mocapdb.connect(db)
    assert ingest(con, [data]).ok
    assert con.execute("SELECT count(*) FROM frames").fetchall() == [(4,)]
    con.close()
    con = mocapdb.connect(db, read_only=True)
    assert con.execute("SELECT count(*) FROM frames").fetchall() == [(4,)]
    con.close()


def test_a_database_path_with_a_question_mark_is_refused_up_front(tmp_path):
    with pytest.raises(mocapdb.MocapdbError, match="cannot open a database whose path holds"):
        mocapdb.connect(tmp_path / "what?" / "m.duckdb")
    assert not (tmp_path / "what?").exists()


def test_two_databases_in_one_folder_keep_their_own_files(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    write_clip(a, "05_01", n_frames=4, seed=1)
    write_clip(b, "06_01", n_frames=5, seed=2)
    one = mocapdb.connect(tmp_path / "mocap.duckdb")
    two = mocapdb.connect(tmp_path / "mocap.db")
    assert ingest(one, [a]).ok and ingest(two, [b]).ok
    assert ingest(one, [a]).ok and ingest(two, [b]).ok  # each re-run sweeps its own orphans
    assert one.frames_dir != two.frames_dir
    assert one.execute("SELECT count(*) FROM frames").fetchall() == [(4,)]
    assert two.execute("SELECT count(*) FROM frames").fetchall() == [(5,)]
    one.close()
    two.close()


def test_a_folder_claimed_by_another_database_is_refused(tmp_path):
    con = mocapdb.connect(tmp_path / "x" / "m.duckdb")
    con.close()
    # A different database whose meta points at the first one's frames folder.
    other = tmp_path / "y" / "n.duckdb"
    con = mocapdb.connect(other)
    con.execute("UPDATE meta SET value = '../x/m.duckdb.frames' WHERE key = 'frames_dir'")
    con.close()
    with pytest.raises(mocapdb.MocapdbError, match="belongs to another mocapdb database"):
        mocapdb.connect(other)


def _copy_database(src, dst, folders=True):
    shutil.copy2(src, dst)
    for leaf in (".frames", ".models") if folders else ():
        shutil.copytree(f"{src}{leaf}", f"{dst}{leaf}")


def _one_clip_database(src, db):
    write_clip(src, "05_01", n_frames=5, seed=1)
    con = mocapdb.connect(db)
    assert ingest(con, [src]).ok
    con.close()


def _frames_per_clip(db):
    con = mocapdb.connect(db, read_only=True)
    try:
        return con.execute(
            "SELECT c.n_frames, (SELECT count(*) FROM frames f WHERE f.clip_id = c.clip_id) "
            "FROM clips c"
        ).fetchall()
    finally:
        con.close()


def test_a_database_copied_with_its_folders_writes_only_its_own(tmp_path):
    """cp of the file and its folders: the copy recorded its original's folder names, so a
    re-ingest into it deleted the original's Parquet file and wrote into its folder. Each
    now uses the folders named after its own file, under its own id."""
    src, a, b = tmp_path / "src", tmp_path / "a.duckdb", tmp_path / "b.duckdb"
    _one_clip_database(src, a)
    _copy_database(a, b)
    write_clip(src, "05_01", n_frames=4, seed=2)  # the file changes: the copy re-ingests it
    con = mocapdb.connect(b)
    assert ingest(con, [src]).replaced == ["05_01"]
    assert con.frames_dir == tmp_path / "b.duckdb.frames"
    ids = [mocapdb.connect(d, read_only=True) for d in (a, b)]
    assert len({c.q.database.meta_value(key="database_id") for c in ids}) == 2
    for c in ids:
        c.close()
    con.close()
    assert _frames_per_clip(a) == [(5, 5)] and _frames_per_clip(b) == [(4, 4)]


def test_a_database_renamed_with_its_folders_reads_and_writes_them(tmp_path):
    src, a, c = tmp_path / "src", tmp_path / "a.duckdb", tmp_path / "c.duckdb"
    _one_clip_database(src, a)
    for leaf in ("", ".frames", ".models"):
        Path(f"{a}{leaf}").rename(f"{c}{leaf}")
    Path(f"{a}.lock").unlink(missing_ok=True)
    # A reader first (the stored view still names a.duckdb.frames), then a writer.
    assert _frames_per_clip(c) == [(5, 5)]
    con = mocapdb.connect(c)
    assert ingest(con, [src]).unchanged == ["05_01"]
    assert con.q.database.meta_value(key="frames_dir") == "c.duckdb.frames"
    con.close()
    assert _frames_per_clip(c) == [(5, 5)] and not Path(f"{a}.frames").exists()


def test_a_database_copied_without_its_folders_beside_its_original_is_refused(tmp_path):
    src, a, b = tmp_path / "src", tmp_path / "a.duckdb", tmp_path / "b.duckdb"
    _one_clip_database(src, a)
    _copy_database(a, b, folders=False)
    with pytest.raises(mocapdb.MocapdbError, match="copy of .*a.duckdb made without its folders"):
        mocapdb.connect(b)
    assert _frames_per_clip(b) == [(5, 5)]  # reading is harmless
    assert _frames_per_clip(a) == [(5, 5)]


@pytest.mark.parametrize(
    "command, target",
    [
        (["export", "05_01", "--format", "amc", "--out"], "{db}"),
        (["export", "05_01", "--format", "bvh", "--out"], "{db}.lock"),
        (["view", "05_01", "--out"], "{db}.frames/05_01.gif"),
        (["plot", "strings", "05_01", "--codebook", "cb", "--out"], "{db}.models/s.png"),
        (["evaluate", "--protocol", "loso", "--out"], "{db}.models"),
    ],
)
def test_an_out_path_never_overwrites_the_database(tmp_path, command, target):
    """`export --out mocap.duckdb` wrote the clip over the database file (exit 0; the file
    then no longer opened); every --out refuses the database's own files and folders."""
    src, db = tmp_path / "src", tmp_path / "m.duckdb"
    _one_clip_database(src, db)
    out = target.format(db=db)
    r = CliRunner().invoke(main, [*command, out, "--db", str(db)])
    assert r.exit_code == 1 and "is the database" in r.output, r.output
    assert _frames_per_clip(db) == [(5, 5)]


def test_a_clip_id_taken_by_another_path_is_refused_unless_replace(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    write_clip(a, "05_01", n_frames=4, seed=1)
    write_clip(b, "05_01", n_frames=6, seed=2)
    db = str(tmp_path / "m.duckdb")
    runner = CliRunner()
    assert runner.invoke(main, ["ingest", str(a), "--db", db]).exit_code == 0
    con = mocapdb.connect(db)
    import_labels(con, write(tmp_path / "l.csv", "clip_id,class\n05_01,walk\n"))
    con.close()
    r = runner.invoke(main, ["ingest", str(b), "--db", db])
    assert r.exit_code == 1 and "is already the clip of" in r.output and "--replace" in r.output
    con = mocapdb.connect(db)
    assert con.execute("SELECT n_frames FROM clips").fetchall() == [(4,)]  # untouched
    assert con.execute("SELECT count(*) FROM labels").fetchall() == [(1,)]
    con.close()
    r = runner.invoke(main, ["ingest", str(a), "--db", db])  # the first path: still unchanged
    assert "unchanged 1" in r.output
    r = runner.invoke(main, ["ingest", str(b), "--db", db, "--replace"])
    assert r.exit_code == 0 and "replaced 1" in r.output
    con = mocapdb.connect(db)
    assert con.execute("SELECT n_frames FROM clips").fetchall() == [(6,)]
    # The label named the other motion: it does not outlive it.
    assert con.execute("SELECT count(*) FROM labels").fetchall() == [(0,)]
    import_labels(con, write(tmp_path / "l.csv", "clip_id,class\n05_01,run\n"))
    con.close()
    # The same file moved to another folder replaces the clip and keeps its label.
    shutil.copytree(b, tmp_path / "moved")
    r = runner.invoke(main, ["ingest", str(tmp_path / "moved"), "--db", db, "--replace"])
    assert r.exit_code == 0 and "replaced 1" in r.output
    con = mocapdb.connect(db)
    assert con.execute("SELECT label FROM labels").fetchall() == [("run",)]
    con.close()


@pytest.mark.parametrize("bad", ["nan", "0", "-30", "inf", "1e-300", "0.0009", "100001"])
def test_a_bad_frame_rate_in_a_clips_csv_refuses_that_clip(tmp_path, bad):
    data = tmp_path / "data"
    write_clip(data, "05_01", n_frames=4, seed=1)
    write_clip(data, "05_02", n_frames=4, seed=2)
    csv = write(data / "clips.csv", f"clip_id,fps\n05_01,{bad}\n05_02,60\n")
    con = mocapdb.connect(tmp_path / "m.duckdb")
    r = ingest(con, [data])
    assert r.ingested == ["05_02"]
    ((path, line, message),) = r.failed
    assert path.endswith("05_01.amc") and f"{csv}:2" in message and "fps must be" in message
    assert con.execute("SELECT fps FROM clips").fetchall() == [(60.0,)]
    con.close()


@pytest.mark.parametrize("bad", ["nan", "0", "-1", "inf"])
def test_a_bad_fps_flag_is_refused(tmp_path, bad):
    write_clip(tmp_path / "data", "05_01", n_frames=4, seed=1)
    r = CliRunner().invoke(
        main, ["ingest", str(tmp_path / "data"), "--db", str(tmp_path / "m.duckdb"), "--fps", bad]
    )
    assert r.exit_code == 2 and "--fps" in r.output
    assert not (tmp_path / "m.duckdb").exists()


def test_fps_of_an_unchanged_file_follows_the_flag(tmp_path):
    data = tmp_path / "data"
    write_clip(data, "05_01", n_frames=4, seed=1)
    con = mocapdb.connect(tmp_path / "m.duckdb")
    ingest(con, [data], fps=60)
    r = ingest(con, [data], fps=30)
    assert r.unchanged == ["05_01"]
    assert con.execute("SELECT fps FROM clips").fetchall() == [(30.0,)]
    con.close()


@pytest.mark.slow
def test_a_database_holding_bad_values_is_skipped_clip_by_clip(data_dir, tmp_path):
    """Values that entered before they were validated stop no job: the clip is skipped
    with a warning and every other clip is encoded and labelled."""
    db = tmp_path / "job.duckdb"
    cmd = ["run", str(data_dir / "cmu"), "--db", str(db), "--model", "cmu", "--labels",
           str(data_dir / "cmu" / "labels.csv"), "--label-column", "category",
           "--labels-source", "cmu", "-q"]  # fmt: skip
    con = mocapdb.connect(db)
    assert ingest(con, [data_dir / "cmu"]).ok
    con.execute("UPDATE clips SET fps = 'nan'::DOUBLE WHERE clip_id = '135_02'")
    con.execute(
        "UPDATE skeleton_bones SET length = 'inf' WHERE subject = '131' AND bone = 'lfemur'"
    )
    n131 = con.execute("SELECT count(*) FROM clips WHERE subject = '131'").fetchall()[0][0]
    con.close()
    r = CliRunner().invoke(main, cmd)
    assert r.exit_code == 0, r.output
    assert "skipped: clip '131_05': its skeleton holds non-finite values" in r.output
    con = mocapdb.connect(db, read_only=True)
    # The frame rate is repaired by the re-ingest (the CSV beside the files has it) ...
    assert con.execute("SELECT fps FROM clips WHERE clip_id = '135_02'").fetchall() == [(120.0,)]
    # ... and the clips of the broken skeleton are skipped, every other one labelled.
    (n,) = con.execute("SELECT count(DISTINCT clip_id) FROM predictions").fetchall()[0]
    assert n131 > 0 and n == 105 - n131
    con.close()


QUERIES = {
    "read_text": "SELECT content AS clip_id FROM read_text('/etc/hostname')",
    "a path as a table": "SELECT * FROM '/etc/hostname'",
    "getenv": "SELECT getenv('HOME') AS clip_id",
    "close the wrapper": "SELECT 1 AS clip_id); DROP TABLE labels; --",
    "two statements": "SELECT 'x' AS clip_id; DROP TABLE labels",
    "copy": "COPY labels TO '/tmp/leak.csv'",
    "attach": "ATTACH '/tmp/other.duckdb' AS other",
    "another catalog": "SELECT clip_id FROM system.main.clips",
}


@pytest.mark.parametrize("case", list(QUERIES))
def test_a_clips_query_cannot_write_or_read_outside(tmp_path, case):
    write_clip(tmp_path / "data", "05_01", n_frames=4, seed=1)
    db = str(tmp_path / "m.duckdb")
    runner = CliRunner()
    runner.invoke(main, ["ingest", str(tmp_path / "data"), "--db", db])
    r = runner.invoke(
        main, ["codebook", "fit", "--db", db, "--codebook", "c", "--clips-query", QUERIES[case]]
    )
    assert r.exit_code == 1 and isinstance(r.exception, SystemExit), repr(r.exception)
    assert "clips-query" in r.stderr
    con = duckdb.connect(db, read_only=True)
    assert con.execute("SELECT count(*) FROM labels").fetchall() == [(0,)]  # still there
    con.close()


def test_structured_clip_options_select_without_sql(tmp_path):
    db = ingested_clips(tmp_path, n_frames=30)
    runner = CliRunner()
    r = runner.invoke(
        main,
        [
            "codebook",
            "fit",
            "--db",
            db,
            "--codebook",
            "c",
            "--levels",
            "3",
            "--clips",
            "05_01,05_03",
            "-q",
        ],
    )
    assert r.exit_code == 0 and "of 2 clips" in r.output, r.output
    r = runner.invoke(main, ["encode", "--db", db, "--codebook", "c", "--subject", "05", "-q"])
    assert r.exit_code == 0 and ": 3 clips" in r.output, r.output
    r = runner.invoke(main, ["encode", "--db", db, "--codebook", "c", "--clips", "nope"])
    assert r.exit_code == 1 and "no such clip: nope" in r.stderr


def test_a_rerun_hashes_only_files_that_look_changed(tmp_path, monkeypatch):
    import os

    from mocapdb.pipeline import ingest_tasks as ingest_module

    data = tmp_path / "data"
    amc1, _ = write_clip(data, "05_01", n_frames=4, seed=1)
    write_clip(data, "05_02", n_frames=4, seed=2)
    con = mocapdb.connect(tmp_path / "m.duckdb")
    ingest(con, [data])
    hashed = []
    real = ingest_module.sha256_of
    monkeypatch.setattr(ingest_module, "sha256_of", lambda p: hashed.append(p.name) or real(p))
    assert ingest(con, [data]).unchanged == ["05_01", "05_02"] and hashed == []
    st = amc1.stat()
    os.utime(amc1, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # touched, same bytes
    r = ingest(con, [data])
    assert r.unchanged == ["05_01", "05_02"] and hashed == ["05_01.amc"]
    hashed.clear()
    assert ingest(con, [data]).unchanged == ["05_01", "05_02"] and hashed == []
    assert len(ingest(con, [data], verify=True).unchanged) == 2 and len(hashed) == 2
    con.close()


def test_limits_are_configurable_from_the_command_line(tmp_path):
    data = tmp_path / "data"
    write_clip(data, "05_01", n_frames=30, seed=1)
    write_clip(data, "05_02", n_frames=5, seed=2)
    db = str(tmp_path / "m.duckdb")
    r = CliRunner().invoke(main, ["ingest", str(data), "--db", db, "--max-frames", "10"])
    assert r.exit_code == 1 and "more than 10 frames" in r.output, r.output
    assert "ingested 1," in r.output  # the other file of the batch still went in


def test_a_moved_file_takes_its_clip_over_without_replace(tmp_path):
    """A file moved to another folder (the old path gone) failed every later run with "clip
    id ... is already the clip of <a path that no longer exists> ... pass --replace", which
    `mocapdb run` does not have. The new path takes the clip over, labels kept."""
    src, db = tmp_path / "src", tmp_path / "m.duckdb"
    _one_clip_database(src, db)
    con = mocapdb.connect(db)
    import_labels(con, write(tmp_path / "l.csv", "clip_id,class\n05_01,walk\n"))
    moved = tmp_path / "moved"
    shutil.move(src, moved)
    r = ingest(con, [moved])
    assert r.ok and r.replaced == ["05_01"], r.failed
    assert con.execute("SELECT source_path FROM clips").fetchall() == [
        (str(moved / "amc" / "05_01.amc"),)
    ]
    assert con.execute("SELECT label FROM labels").fetchall() == [("walk",)]
    con.close()


@pytest.mark.parametrize("fps", ["1e-300", "0"])
def test_ingest_refuses_a_frame_rate_below_the_floor(tmp_path, fps):
    write_clip(tmp_path / "data", "05_01", n_frames=4, seed=1)
    r = CliRunner().invoke(
        main, ["ingest", str(tmp_path / "data"), "--db", str(tmp_path / "m.duckdb"), "--fps", fps]
    )
    assert r.exit_code == 2, r.output
    assert "fps must be a finite number in [0.001, 100000]" in r.output, r.output
    assert not (tmp_path / "m.duckdb").exists()
