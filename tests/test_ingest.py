from __future__ import annotations

import os
import shutil
import subprocess
import sys

import duckdb
import numpy as np
import pytest
from click.testing import CliRunner
from factories import (
    SMALL_BONES,
    SkeletonSpec,
    amc_text,
    asf_text,
    random_frames,
    write,
    write_clip,
)
from processes import kill_when, rows_at_least

import mocapdb
from mocapdb.cli import main
from mocapdb.errors import DatabaseLockedError
from mocapdb.pipeline.ingest import BATCH, ingest, sha256_of
from mocapdb.pipeline.label_sets import import_labels


def counts(con):
    return con.execute(
        "SELECT (SELECT count(*) FROM clips), (SELECT count(*) FROM frames), "
        "(SELECT coalesce(sum(n_frames), 0) FROM clips)"
    ).fetchall()[0]


def assert_consistent(con):
    """Every clip row has exactly its frames, numbered 1..n, and no frame lacks a clip."""
    bad = con.execute("""
        SELECT c.clip_id, c.n_frames, count(f.frame), min(f.frame), max(f.frame)
        FROM clips c LEFT JOIN frames f USING (clip_id)
        GROUP BY ALL
        HAVING count(f.frame) <> c.n_frames OR min(f.frame) <> 1 OR max(f.frame) <> c.n_frames
    """).fetchall()
    assert bad == []
    orphans = con.execute(
        "SELECT count(*) FROM frames WHERE clip_id NOT IN (SELECT clip_id FROM clips)"
    ).fetchall()[0][0]
    assert orphans == 0


# -- the real corpus ----------------------------------------------------------------------


def test_real_corpus(real_db):
    con = mocapdb.connect(real_db, read_only=True)
    assert counts(con) == (392, 193_962, 193_962)
    assert_consistent(con)
    by_corpus = dict(con.execute("SELECT corpus, count(*) FROM clips GROUP BY 1").fetchall())
    assert by_corpus == {"hdm05": 287, "cmu": 36, "extra": 69}
    # Frame rates from the CSVs: CMU subject 60 was captured at 60 fps.
    assert con.execute("SELECT DISTINCT fps FROM clips WHERE subject = '60'").fetchall() == [
        (60.0,)
    ]
    row = con.execute(
        "SELECT pose[1:6] FROM frames WHERE clip_id = 'HDM_bd_depositFloorR_001_120' AND frame = 1"
    ).fetchall()[0][0]
    assert row == [5.19708, 17.2839, -4.18609, 248.435, 87.4513, -96.5087]
    # The long view names every value.
    v = con.execute("""
        SELECT value FROM frame_values
        WHERE clip_id = '02_01' AND frame = 1 AND bone = 'lhumerus' AND dof = 'rz'
    """).fetchall()
    assert v == [(64.939,)]
    parts = con.execute(
        "SELECT part, count(*) FROM skeleton_dofs WHERE subject = 'bd' GROUP BY 1 ORDER BY 1"
    ).fetchall()
    assert parts == [
        ("lhand", 12),
        ("lleg", 7),
        ("rhand", 12),
        ("rleg", 7),
        ("torso", 21),
        ("translation", 3),
    ]
    # Bones without DOFs are kept in skeleton_bones.
    hip = con.execute(
        "SELECT dofs, parent FROM skeleton_bones WHERE subject = 'bd' AND bone = 'lhipjoint'"
    ).fetchall()
    assert hip == [([], None)]
    con.close()


def test_real_corpus_is_readable_by_a_plain_duckdb_client(real_db, monkeypatch):
    # The stored view reads the frames folder by its path relative to the database, as a
    # plain client started in the database's folder (the usual `duckdb corpus.duckdb`) does.
    monkeypatch.chdir(real_db.parent)
    plain = duckdb.connect(real_db.name, read_only=True)
    assert plain.execute("SELECT count(*) FROM frames").fetchall() == [(193_962,)]
    plain.close()


def test_a_moved_database_reads_its_own_files(tmp_path, monkeypatch):
    from conftest import copy_db

    data = tmp_path / "data"
    for i in (1, 2):
        write_clip(data, f"05_0{i}", n_frames=4, seed=i)
    con = mocapdb.connect(tmp_path / "a" / "m.duckdb")
    ingest(con, [data])
    con.close()
    moved = copy_db(tmp_path / "a" / "m.duckdb", tmp_path / "b")
    moved.rename(moved.with_name("renamed.duckdb"))  # its folders keep their recorded names
    import shutil

    shutil.rmtree(tmp_path / "a")  # the original is gone: the copy must not need it
    con = mocapdb.connect(tmp_path / "b" / "renamed.duckdb", read_only=True)
    assert con.execute("SELECT count(*) FROM frames").fetchall() == [(8,)]
    con.close()
    monkeypatch.chdir(tmp_path / "b")
    plain = duckdb.connect("renamed.duckdb", read_only=True)
    assert plain.execute("SELECT count(*) FROM frames").fetchall() == [(8,)]
    plain.close()


# -- synthetic: idempotence, replacement, bad files ----------------------------------------


@pytest.fixture
def corpus(tmp_path):
    folder = tmp_path / "data"
    for i in range(1, 5):
        write_clip(folder, f"07_0{i}", n_frames=3 + i, seed=i)
    return folder


@pytest.fixture
def dbfile(tmp_path):
    return tmp_path / "db" / "m.duckdb"


def test_ingest_is_idempotent(corpus, dbfile):
    dbfile.parent.mkdir()
    con = mocapdb.connect(dbfile)
    r1 = ingest(con, [corpus])
    assert sorted(r1.ingested) == ["07_01", "07_02", "07_03", "07_04"] and r1.ok
    before = counts(con)
    r2 = ingest(con, [corpus])
    assert r2.ingested == [] and sorted(r2.unchanged) == sorted(r1.ingested)
    assert counts(con) == before == (4, 4 + 5 + 6 + 7, 22)
    assert len(list(con.frames_dir.rglob("*.parquet"))) == 4
    assert_consistent(con)


def test_changed_file_replaces_its_clip(corpus, dbfile):
    dbfile.parent.mkdir()
    con = mocapdb.connect(dbfile)
    ingest(con, [corpus])
    spec = SkeletonSpec()
    new = random_frames(spec, 9, 99)
    write(corpus / "amc" / "07_02.amc", amc_text(spec, new))
    r = ingest(con, [corpus])
    assert r.replaced == ["07_02"] and sorted(r.unchanged) == ["07_01", "07_03", "07_04"]
    got = con.execute("SELECT pose FROM frames WHERE clip_id = '07_02' ORDER BY frame").fetchall()
    assert np.array_equal(np.array([g[0] for g in got]), new)
    assert counts(con)[0] == 4
    assert len(list(con.frames_dir.rglob("*.parquet"))) == 4  # old file removed
    assert_consistent(con)


def test_bad_file_is_reported_and_the_rest_goes_in(corpus, dbfile):
    dbfile.parent.mkdir()
    text = (corpus / "amc" / "07_03.amc").read_text().replace("ltibia", "lknee", 1)
    write(corpus / "amc" / "07_03.amc", text)
    write(corpus / "amc" / "99_01.amc", "garbage")  # no skeleton 99.asf
    con = mocapdb.connect(dbfile)
    r = ingest(con, [corpus])
    assert sorted(r.ingested) == ["07_01", "07_02", "07_04"]
    failed = {os.path.basename(p): (line, msg) for p, line, msg in r.failed}
    assert failed["07_03.amc"][0] is not None and "unknown bone 'lknee'" in failed["07_03.amc"][1]
    assert "no skeleton found" in failed["99_01.amc"][1]
    assert con.execute("SELECT count(*) FROM clips WHERE clip_id = '07_03'").fetchall() == [(0,)]
    stored = con.execute("SELECT source_path, line FROM ingest_failures ORDER BY 1").fetchall()
    assert [os.path.basename(p) for p, _ in stored] == ["07_03.amc", "99_01.amc"]
    # Fixing the file clears its failure.
    write_clip(corpus, "07_03", n_frames=3, seed=3)
    r = ingest(con, [corpus])
    assert r.ingested == ["07_03"]
    assert [
        os.path.basename(p)
        for (p,) in con.execute("SELECT source_path FROM ingest_failures").fetchall()
    ] == ["99_01.amc"]
    assert_consistent(con)


def test_a_named_fifo_is_refused_and_the_rest_goes_in(corpus, dbfile):
    # Opening a FIFO waits for a writer: the ingest hung. In a subprocess, so that a
    # regression fails on the timeout instead of hanging the suite.
    fifo = corpus / "amc" / "07_09.amc"
    os.mkfifo(fifo)
    good = corpus / "amc" / "07_01.amc"
    cmd = [sys.executable, "-m", "mocapdb", "ingest", str(fifo), str(good), "--db", str(dbfile)]
    done = subprocess.run(
        [*cmd, "--executor", "serial", "-q"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 1, done.stderr
    assert f"error: {fifo}: not a regular file, expected an AMC file" in done.stderr
    assert "ingested 1," in done.stdout
    con = mocapdb.connect(dbfile, read_only=True)
    assert con.execute("SELECT clip_id FROM clips").fetchall() == [("07_01",)]
    assert con.execute("SELECT source_path FROM ingest_failures").fetchall() == [(str(fifo),)]
    con.close()


def test_a_fifo_named_like_a_frame_rate_table_is_not_read(corpus, dbfile):
    # The frame-rate lookup opened every *.csv beside the motion files: a FIFO so named hung
    # the ingest. In a subprocess with a timeout, as above.
    os.mkfifo(corpus / "amc" / "rates.csv")
    good = corpus / "amc" / "07_01.amc"
    cmd = [sys.executable, "-m", "mocapdb", "ingest", str(good), "--db", str(dbfile), "-q"]
    done = subprocess.run(
        [*cmd, "--executor", "serial"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0 and "ingested 1," in done.stdout, done.stderr


def test_a_worker_refuses_a_file_swapped_for_a_fifo(corpus, tmp_path):
    """A file the driver saw regular but that is a FIFO by the time a worker hashes it."""
    import signal

    from mocapdb.ingest.limits import DEFAULT_LIMITS
    from mocapdb.ingest.scan import plan
    from mocapdb.pipeline.ingest_tasks import ParseTask, parse_file

    (src,), _ = plan([corpus / "amc" / "07_01.amc"])
    src.amc.unlink()
    os.mkfifo(src.amc)

    def waited(*_):
        raise TimeoutError(f"{src.amc}: opened a FIFO and waited for a writer")

    before = signal.signal(signal.SIGALRM, waited)
    signal.alarm(20)
    try:
        res = parse_file(ParseTask(src, str(tmp_path / "frames"), DEFAULT_LIMITS))
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, before)
    assert res.error == (
        str(src.amc),
        None,
        "not a regular file, expected a motion or skeleton file",
    )


def test_explicit_asf_and_fps(tmp_path, dbfile):
    dbfile.parent.mkdir()
    asf = write(tmp_path / "actor.asf", asf_text())
    frames = random_frames(SkeletonSpec(), 4, 1)
    write(tmp_path / "takes" / "walk.amc.gz", amc_text(SkeletonSpec(), frames), gz=True)
    con = mocapdb.connect(dbfile)
    r = ingest(con, [tmp_path / "takes"], asf=asf, fps=60, corpus="lab")
    assert r.ingested == ["walk"]
    row = con.execute("SELECT subject, fps, corpus, n_frames FROM clips").fetchall()
    assert row == [("actor", 60.0, "lab", 4)]


def test_an_empty_corpus_name_is_refused(corpus, con):
    with pytest.raises(ValueError, match=r"^'corpus' must be a non-empty name \(got ''\)$"):
        ingest(con, [corpus], corpus="")
    assert counts(con) == (0, 0, 0)


def test_a_file_ingested_with_asf_keeps_its_skeleton_on_later_runs(tmp_path, dbfile):
    # A later run without --asf (as `mocapdb run` always is) refused the unchanged file
    # ("no skeleton found") and recorded a failure that an unchanged run then kept.
    asf = write(tmp_path / "rig" / "02.asf", asf_text())  # where no naming rule looks
    spec = SkeletonSpec()
    amc = write(tmp_path / "takes" / "amc" / "02_01.amc", amc_text(spec, random_frames(spec, 4)))
    con = mocapdb.connect(dbfile)
    assert ingest(con, [amc], asf=asf).ingested == ["02_01"]
    r = ingest(con, [amc])
    assert r.ok and r.unchanged == ["02_01"], r.failed
    con.q.ingest.record_failure(source_path=str(amc), line=None, message="an older failure")
    assert ingest(con, [amc], asf=asf).unchanged == ["02_01"]
    assert con.execute("SELECT count(*) FROM ingest_failures").fetchall() == [(0,)]
    write(amc, amc_text(spec, random_frames(spec, 6, seed=1)))  # changed: read with that ASF
    r = ingest(con, [amc])
    assert r.ok and r.replaced == ["02_01"], r.failed
    row = con.execute("SELECT subject, asf_path, n_frames FROM clips").fetchall()
    assert row == [("02", str(asf.resolve()), 6)]
    assert_consistent(con)


def test_other_skeleton_for_a_known_subject_is_refused(corpus, dbfile, tmp_path):
    dbfile.parent.mkdir()
    con = mocapdb.connect(dbfile)
    ingest(con, [corpus])
    other = tmp_path / "other"
    spec = SkeletonSpec(bones=SkeletonSpec().bones[:3])
    write(other / "asf" / "07.asf", asf_text(spec))
    write(other / "amc" / "07_09.amc", amc_text(spec, random_frames(spec, 2)))
    r = ingest(con, [other])
    assert "already has a different skeleton" in r.failed[0][2]


def test_orphan_parquet_files_are_invisible_and_swept(corpus, dbfile):
    dbfile.parent.mkdir()
    con = mocapdb.connect(dbfile)
    ingest(con, [corpus])
    root = con.frames_dir
    orphan = root / "subject=07" / "07_01.deadbeefdeadbeef.parquet"
    (root / "subject=07").glob("07_01.*.parquet").__next__().rename(orphan)
    # The clip row now points to a missing file and the orphan is not referenced.
    con.execute("DELETE FROM clips WHERE clip_id = '07_01'")
    con.refresh_frames_view()
    assert con.execute("SELECT count(*) FROM frames WHERE clip_id = '07_01'").fetchall() == [(0,)]
    r = ingest(con, [corpus])
    assert r.ingested == ["07_01"] and not orphan.exists()
    assert_consistent(con)


@pytest.mark.slow
def test_kill_minus_9_mid_ingest_then_rerun(data_dir, tmp_path):
    db = tmp_path / "k.duckdb"
    cmd = [sys.executable, "-m", "mocapdb", "ingest", str(data_dir), "--db", str(db), "-q"]
    killed_with_partial = 0
    # Clips are committed BATCH files at a time, so the 432 files take 4 commits: kill at
    # a random moment after the run's first commit (the second run starts from what the
    # first left, its own first commit adds a batch).
    # On a busy machine a run may end before the kill lands: then start again from empty,
    # up to four runs in all.
    assert 432 > 3 * BATCH
    n_clips = 0
    for seed in range(4):
        if seed >= 2 and killed_with_partial:
            break
        if n_clips == 432:
            for f in tmp_path.glob("k.duckdb*"):
                shutil.rmtree(f) if f.is_dir() else f.unlink()
            n_clips = 0
        killed, _ = kill_when(cmd, rows_at_least(db, "clips", n_clips + 1), extra_s=0.3, seed=seed)
        con = mocapdb.connect(db)
        n_clips = counts(con)[0]
        assert_consistent(con)
        con.close()
        killed_with_partial += killed and 0 < n_clips < 432
    assert killed_with_partial >= 1, "no kill landed mid-ingest; the test proved nothing"
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    con = mocapdb.connect(db)
    # Every file of the shared corpus: 392 AMC clips and 40 BVH trials.
    assert counts(con) == (432, 211_038, 211_038)
    assert_consistent(con)
    assert len(list(con.frames_dir.rglob("*.parquet"))) == 432  # no orphan left


def test_second_writer_gets_a_clear_lock_error(dbfile):
    dbfile.parent.mkdir()
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time, mocapdb; c = mocapdb.connect(sys.argv[1]); print('ready', flush=True);"
            " time.sleep(30)",
            str(dbfile),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "ready"
        with pytest.raises(DatabaseLockedError, match="locked by another process"):
            mocapdb.connect(dbfile)
        cli = subprocess.run(
            [sys.executable, "-m", "mocapdb", "ingest", str(dbfile.parent), "--db", str(dbfile)],
            capture_output=True,
            text=True,
        )
        assert cli.returncode == 1 and "locked by another process" in cli.stderr
    finally:
        holder.kill()
        holder.wait()


# -- labels --------------------------------------------------------------------------------


def test_labels_import_replace_and_unknown(corpus, dbfile, tmp_path):
    dbfile.parent.mkdir()
    con = mocapdb.connect(dbfile)
    ingest(con, [corpus])
    csv = write(tmp_path / "moves.csv", "clip_id,move\n07_01,walk\n07_02,run\n42_01,jump\n")
    r = import_labels(con, csv, label_column="move")
    assert (r.source, r.imported, r.unknown) == ("moves", 2, ["42_01"])
    write(csv, "clip_id,move\n07_03,walk\n")
    r = import_labels(con, csv, label_column="move")
    assert con.execute("SELECT clip_id, label, source FROM labels").fetchall() == [
        ("07_03", "walk", "moves")
    ]
    import_labels(con, csv, label_column="move", source="other")
    assert con.execute("SELECT count(*) FROM labels").fetchall() == [(2,)]
    with pytest.raises(mocapdb.MocapdbError, match="'klass' is not a column"):
        import_labels(con, csv, label_column="klass")
    write(csv, "clip_id,move\n07_03,walk\n07_03,run\n")
    with pytest.raises(mocapdb.MocapdbError, match="more than one label"):
        import_labels(con, csv, label_column="move")
    # A class named "unknown" could not be told from the open-set decision of that name.
    write(csv, "clip_id,move\n07_03,walk\n07_01,unknown\n")
    with pytest.raises(mocapdb.MocapdbError, match="clip '07_01' is labelled 'unknown'"):
        import_labels(con, csv, label_column="move", source="other")
    assert con.execute("SELECT count(*) FROM labels").fetchall() == [(2,)]


def test_real_labels(real_db, data_dir, tmp_path):
    import shutil

    db = tmp_path / "copy.duckdb"
    shutil.copy(real_db, db)
    con = mocapdb.connect(db)
    r = import_labels(con, data_dir / "hdm05" / "labels.csv", source="hdm05")
    assert r.imported == 287 and r.unknown == []
    r = import_labels(con, data_dir / "cmu" / "labels.csv", label_column="category", source="cmu")
    assert r.imported == 36
    walks = con.execute(
        "SELECT count(*) FROM labels WHERE source = 'cmu' AND label = 'Walk'"
    ).fetchall()
    assert walks == [(10,)]


def test_a_folder_scan_finds_motion_files_in_path_order_and_reports_what_it_cannot_read(
    tmp_path, monkeypatch
):
    """Files under a folder come back resolved, each once, in the order of sorted paths
    (part by part: 'a/b' before 'a-c'); symlinked folders are not entered; a link loop, a
    dangling link and a folder that cannot be listed are errors naming their path."""
    from mocapdb.ingest.scan import scan_amc_files

    top = tmp_path / "top"
    for rel in ["a/b/01_01.amc", "a-c/02_01.AMC", "a/x.bvh.gz", "a/notes.txt", "z.amc.gz"]:
        write(top / rel, "x")
    (top / "a" / "dir.amc").mkdir()  # a folder named like a motion file is no file
    (top / "linked").symlink_to(top / "a", target_is_directory=True)
    (top / "loop.amc").symlink_to(top / "loop.amc")
    (top / "gone.amc").symlink_to(tmp_path / "nowhere.amc")
    (top / "alias.amc").symlink_to(top / "z.amc.gz")
    (top / "locked").mkdir()
    write(top / "locked" / "03_01.amc", "x")
    real_scandir = os.scandir

    def scandir(path):
        if os.fspath(path).endswith("locked"):
            raise PermissionError(13, "Permission denied")
        return real_scandir(path)

    monkeypatch.setattr(os, "scandir", scandir)
    files, errors = scan_amc_files([top])
    root = top.resolve()
    assert files == [
        root / "a" / "b" / "01_01.amc",
        root / "a" / "x.bvh.gz",
        root / "a-c" / "02_01.AMC",
        root / "z.amc.gz",  # alias.amc resolves to it: once
    ]
    assert sorted(str(e) for e in errors) == [
        f"{top / 'gone.amc'}: cannot read file: No such file or directory",
        f"{top / 'locked'}: cannot list folder: Permission denied",
        f"{top / 'loop.amc'}: cannot read file: Too many levels of symbolic links",
    ]


def test_a_bvh_without_channels_fails_alone(tmp_path, dbfile):
    """A hierarchy that moves no joint parses (an (n, 0) motion), but as a clip its empty
    pose lists made DuckDB refuse the batch's frames ('list_size needs to be a strict
    positive integer'), with no file named. It is that file's failure; the rest go in."""
    from test_bvh import GOOD

    still = "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 0\n  End Site\n  {\n"
    still += "    OFFSET 0 5 0\n  }\n}\nMOTION\nFrames: 3\nFrame Time: 0.04\n\n\n\n"
    bad, good = write(tmp_path / "still.bvh", still), write(tmp_path / "good.bvh", GOOD)
    con = mocapdb.connect(dbfile)
    try:
        r = ingest(con, [bad, good])
        assert r.ingested == ["good.bvh"]
        assert r.failed == [(str(bad), None, "no channels: the hierarchy moves no joint")]
    finally:
        con.close()


# -- --asf beside the naming rules ---------------------------------------------------------


def _ingest_cli(*args):
    return CliRunner().invoke(main, ["ingest", *map(str, args)])


def test_an_asf_that_agrees_with_the_naming_rules(tmp_path):
    data = tmp_path / "data"
    amc, _ = write_clip(data, "05_01", n_frames=4)
    found = (data / "asf" / "05.asf").resolve()
    # The same skeleton elsewhere, with CRLF line endings and another comment.
    same = write(tmp_path / "copy.asf", asf_text(comment="a copy").replace("\n", "\r\n"))
    db = tmp_path / "m.duckdb"
    for asf in (found, same):
        r = _ingest_cli(amc, "--db", db, "--asf", asf, "--verify")
        assert r.exit_code == 0, r.output
    con = mocapdb.connect(db, read_only=True)
    # The naming rules' pairing is the one stored: a later run without --asf agrees.
    assert con.execute("SELECT subject, asf_path FROM clips").fetchall() == [("05", str(found))]
    con.close()
    r = _ingest_cli(amc, "--db", db)
    assert r.exit_code == 0 and "unchanged 1, failed 0" in r.output, r.output


def test_an_asf_that_conflicts_with_the_naming_rules_refuses_the_file(tmp_path):
    # --asf was ignored without a word when the rules found a skeleton: 05_01 went in with
    # 05.asf although the user had named another one.
    data = tmp_path / "data"
    paired, _ = write_clip(data, "05_01", n_frames=4)
    other = SkeletonSpec(bones=SkeletonSpec().bones[:5])
    asf = write(tmp_path / "actor.asf", asf_text(other))
    write(data / "takes" / "walk.amc", amc_text(other, random_frames(other, 3)))  # no rule
    db = tmp_path / "m.duckdb"
    found = (data / "asf" / "05.asf").resolve()
    expected = (
        f"error: {paired.resolve()}: --asf {asf.resolve()} is another skeleton than {found}, "
        "which the naming rules pair it with: leave out --asf (it names the skeleton of files "
        "no rule pairs) or pass that file"
    )
    r = _ingest_cli(data, "--db", db, "--asf", asf)
    assert r.exit_code == 1
    assert r.stderr.strip().splitlines() == [expected]
    assert "ingested 1, replaced 0, unchanged 0, failed 1" in r.output  # walk, with actor.asf
    con = mocapdb.connect(db, read_only=True)
    assert con.execute("SELECT clip_id, subject FROM clips").fetchall() == [("walk", "actor")]
    con.close()
    # Once ingested by the rules, the file is still refused with a conflicting --asf, not
    # skipped as unchanged.
    assert _ingest_cli(data, "--db", db).exit_code == 0
    r = _ingest_cli(paired, "--db", db, "--asf", asf)
    assert r.exit_code == 1 and r.stderr.strip().splitlines() == [expected], r.output


# -- an ASF edited in place ------------------------------------------------------------------


def _rows(db):
    """What an ingest writes, counted (duplicates would show), and subject 05's skeleton."""
    con = duckdb.connect(str(db), read_only=True)
    try:
        return con.execute("""
            SELECT (SELECT list(clip_id ORDER BY clip_id) FROM clips),
                   (SELECT count(*) FROM skeletons), (SELECT count(*) FROM skeleton_bones),
                   (SELECT count(*) FROM skeleton_dofs), (SELECT count(*) FROM ingest_failures),
                   (SELECT sha256 FROM skeletons WHERE subject = '05'),
                   (SELECT length FROM skeleton_bones WHERE subject = '05' AND bone = 'ltibia')
        """).fetchone()
    finally:
        con.close()


def _edited_corpus(tmp_path, edit):
    """Two clips of subject 05 ingested, encoded with a codebook; then its ASF edited in place
    by ``edit`` (text -> text) and a new clip 05_03 written for the edited skeleton."""
    data, db = tmp_path / "data", tmp_path / "m.duckdb"
    for i in (1, 2):
        write_clip(data, f"05_0{i}", n_frames=8, seed=i)
    assert _ingest_cli(data, "--db", db).exit_code == 0
    for args in (["codebook", "fit", "--levels", "2", "-q"], ["encode", "-q"]):
        r = CliRunner().invoke(main, [*args, "--db", str(db), "--codebook", "cb"])
        assert r.exit_code == 0, r.output
    before = _rows(db)
    asf = (data / "asf" / "05.asf").resolve()
    text, spec = edit(asf.read_text())
    asf.write_text(text)
    write(data / "amc" / "05_03.amc", amc_text(spec, random_frames(spec, 5, seed=3)))
    return data, db, asf, before


def _longer_tibia(text):
    assert text.count("length 4.5\n") == 1  # ltibia's (see factories.asf_text)
    return text.replace("length 4.5\n", "length 4.75\n"), SkeletonSpec()


def _codes_of_05(db):
    con = duckdb.connect(str(db), read_only=True)
    try:
        return con.execute(
            "SELECT count(*) FROM frame_codes WHERE clip_id IN ('05_01', '05_02')"
        ).fetchone()[0]
    finally:
        con.close()


def test_an_asf_edited_in_place_is_noticed_and_adopted_only_with_replace(tmp_path):
    # The edited ASF was never read again: its rows stayed the old ones, and 05_03 was
    # refused with "subject '05' already has a different skeleton (X); X does not match it".
    data, db, asf, before = _edited_corpus(tmp_path, _longer_tibia)
    assert before[0] == ["05_01", "05_02"] and before[6] == 4.5 and _codes_of_05(db) > 0
    amc = (data / "amc" / "05_03.amc").resolve()
    refused = [
        f"error: {amc}: its skeleton {asf} was edited since subject '05' was stored from it, "
        "and the subject's 2 stored clips were read with the old one: ingest again with "
        "--replace to adopt the edited one for them too, or restore the file"
    ]
    for _ in range(2):  # refused again, nothing written twice
        r = _ingest_cli(data, "--db", db)
        assert r.exit_code == 1 and r.stderr.strip().splitlines() == refused, r.output
        assert "ingested 0, replaced 0, unchanged 2, failed 1" in r.output
        assert _rows(db) == (*before[:4], 1, *before[5:])
        assert _codes_of_05(db) > 0  # the stored clips keep all that was computed from them
    r = _ingest_cli(data, "--db", db, "--replace")
    assert r.exit_code == 0, r.output
    assert (
        f"note: subject '05': adopted the edited skeleton {asf} for its 2 stored clips; "
        "what was computed from them with the old one (codes, strings, histograms, "
        "predictions, segments, neighbours) was dropped"
    ) in r.output
    assert "ingested 1, replaced 0, unchanged 2, failed 0" in r.output
    after = _rows(db)
    assert after == (["05_01", "05_02", "05_03"], *before[1:4], 0, sha256_of(asf), 4.75)
    assert _codes_of_05(db) == 0
    # Idempotent: with or without --replace, a re-run changes nothing and says nothing.
    for extra in ([], ["--replace"]):
        r = _ingest_cli(data, "--db", db, *extra)
        assert r.exit_code == 0 and "note:" not in r.output, r.output
        assert "ingested 0, replaced 0, unchanged 3, failed 0" in r.output
        assert _rows(db) == after
    con = mocapdb.connect(db, read_only=True)
    assert_consistent(con)
    con.close()


def _two_dof_tibia(text):
    bones = tuple((n, p, ("rx", "rz") if n == "ltibia" else d) for n, p, d in SMALL_BONES)
    spec = SkeletonSpec(bones=bones)
    return asf_text(spec), spec


def test_an_asf_edited_in_its_dofs_is_refused_even_with_replace(tmp_path):
    data, db, asf, before = _edited_corpus(tmp_path, _two_dof_tibia)
    amc = (data / "amc" / "05_03.amc").resolve()
    head = (
        f"error: {amc}: its skeleton {asf} was edited since subject '05' was stored from it, "
        "and the subject's 2 stored clips were read with the old one; the edit changes DOFs "
        "(bone 'ltibia': rx -> rx rz), so those clips cannot adopt it"
    )
    tail = ": restore the file, or ingest the edited skeleton's clips into another database"
    for extra, why in (([], ""), (["--replace"], ", even with --replace")):
        r = _ingest_cli(data, "--db", db, *extra)
        assert r.exit_code == 1 and r.stderr.strip().splitlines() == [head + why + tail]
        assert _rows(db) == (*before[:4], 1, *before[5:])
        assert _codes_of_05(db) > 0
