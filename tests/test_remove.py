"""`mocapdb remove`: clips out of a database with everything derived from them, and the
ingest note that names clips whose files are gone (a deleted take, a renamed file)."""

from __future__ import annotations

import dataclasses

import duckdb
import pytest
from click.testing import CliRunner
from conftest import copy_db
from factories import write, write_clip

import mocapdb
import mocapdb.sql
from mocapdb.cli import main
from mocapdb.pipeline.ingest import ingest

# Every table with a clip_id column: after a removal none holds a row of a removed clip.
CLIP_TABLES = (
    "clips",
    "labels",
    "frame_codes",
    "motion_strings",
    "pose_histograms",
    "scores",
    "clip_vectors",
    "predictions",
    "segments",
    "neighbors",
)
# 02_01, 03_02, 01_03, ...: more clips than a neighbour list holds (10), so that a list
# which named a removed clip has a clip to take its place.
CLIPS = [f"0{i % 3 + 1}_{i:02d}" for i in range(1, 14)]
K = 10


def cli(*args):
    return CliRunner().invoke(main, list(map(str, args)))


@pytest.fixture(scope="module")
def job_folder(tmp_path_factory):
    """Thirteen synthetic clips after `mocapdb run --model m`: labels, a model, codes, strings,
    predictions and neighbours."""
    root = tmp_path_factory.mktemp("remove_job")
    rows = []
    for i, clip_id in enumerate(CLIPS, start=1):
        write_clip(root / "data", clip_id, n_frames=60, seed=i)
        rows.append(f"{clip_id},{'walk' if i % 2 else 'run'}\n")
    write(root / "labels.csv", "clip_id,class\n" + "".join(rows))
    r = cli(*run_args(root, root / "m.duckdb"))
    assert r.exit_code == 0, r.output
    return root


def run_args(root, db):
    data = root / "data"
    return ["run", data, "--db", db, "--model", "m", "--labels", root / "labels.csv", "-q"]


@pytest.fixture
def job(job_folder, tmp_path):
    """A writable copy of the job's database and of its data folder."""
    import shutil

    shutil.copytree(job_folder / "data", tmp_path / "data")
    shutil.copy(job_folder / "labels.csv", tmp_path / "labels.csv")
    db = copy_db(job_folder / "m.duckdb", tmp_path / "db")
    # The copy's clips point at the module's files: re-point them at this test's copy.
    con = duckdb.connect(str(db))
    con.execute(
        "UPDATE clips SET source_path = replace(source_path, ?, ?)",
        [str((job_folder / "data").resolve()), str((tmp_path / "data").resolve())],
    )
    con.close()
    return tmp_path, db


def rows_of(db, clip_ids) -> dict[str, int]:
    con = duckdb.connect(str(db), read_only=True)
    try:
        out = {}
        for table in CLIP_TABLES:
            extra = " OR neighbor_id IN ?" if table == "neighbors" else ""
            q = f"SELECT count(*) FROM {table} WHERE clip_id IN ?{extra}"
            out[table] = con.execute(q, [clip_ids] * (2 if extra else 1)).fetchone()[0]
        return out
    finally:
        con.close()


def all_rows(db) -> dict[str, int]:
    con = duckdb.connect(str(db), read_only=True)
    try:
        return {t: con.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in CLIP_TABLES}
    finally:
        con.close()


def frames_files(db) -> list[str]:
    return sorted(p.name.split(".")[0] for p in db.parent.glob(db.name + ".frames/*/*.parquet"))


def test_a_deleted_and_a_renamed_file_are_named_then_removed_whole(job):
    root, db = job
    amc = root / "data" / "amc"
    (amc / "01_03.amc").rename(amc / "01_99.amc")  # renamed: its stem is its clip id
    (amc / "03_05.amc").unlink()  # a deleted take
    r = cli(*run_args(root, db))
    assert r.exit_code == 0, r.output
    assert (
        "note: 2 stored clips whose file is gone: 01_03 (now 01_99), 03_05; "
        "`mocapdb remove --missing`" in r.output
    ), r.output
    gone = ["01_03", "03_05"]
    held = rows_of(db, gone)
    assert all(held[t] > 0 for t in CLIP_TABLES if t != "segments"), held

    before = all_rows(db)
    r = cli("remove", "--missing", "--dry-run", "--db", db)
    assert r.exit_code == 0, r.output
    assert r.output.splitlines() == [
        "would remove: 01_03",
        "would remove: 03_05",
        "note: model 'm' was trained on 2 of them: it keeps what it learnt (train it again "
        "to forget them)",
        "note: model 'm:ranges' was trained on 2 of them: it keeps what it learnt (train it "
        "again to forget them)",
        "would remove 2 clips",
    ]
    assert all_rows(db) == before

    r = cli("remove", "--missing", "--db", db)
    assert r.exit_code == 0, r.output
    assert r.output.splitlines()[-1] == "removed 2 clips"
    assert rows_of(db, gone) == dict.fromkeys(CLIP_TABLES, 0)
    assert frames_files(db) == sorted({*CLIPS, "01_99"} - set(gone))
    con = mocapdb.connect(db, read_only=True)
    try:
        in_view = con.execute("SELECT DISTINCT clip_id FROM frames ORDER BY 1").fetchall()
        assert [c for (c,) in in_view] == sorted({*CLIPS, "01_99"} - set(gone))
    finally:
        con.close()

    # The next run says nothing of them, adds nothing back and ranks the clips whose
    # neighbour lists named a removed one again: every clip has a full list.
    r = cli(*run_args(root, db))
    assert r.exit_code == 0, r.output
    assert "ingested 0, replaced 0, unchanged 12" in r.output and "gone" not in r.output
    con = duckdb.connect(str(db), read_only=True)
    try:
        per_clip = con.execute(
            "SELECT c.clip_id, (SELECT count(*) FROM neighbors n WHERE n.clip_id = c.clip_id),"
            " (SELECT count(*) FROM predictions p WHERE p.clip_id = c.clip_id) "
            "FROM clips c ORDER BY 1"
        ).fetchall()
    finally:
        con.close()
    assert [(c, n, p) for c, n, p in per_clip] == [(c, K, 1) for c, _, _ in per_clip]
    assert len(per_clip) == 12


def test_a_clip_removed_by_id_whose_file_is_there_comes_back_at_the_next_ingest(job):
    root, db = job
    r = cli("remove", "02_01", "--db", db)
    assert r.exit_code == 0, r.output
    assert (
        "note: the file of 02_01 is still there: the next ingest of its folder adds it back"
        in r.output
    )
    assert rows_of(db, ["02_01"]) == dict.fromkeys(CLIP_TABLES, 0)
    assert all_rows(db)["clips"] == len(CLIPS) - 1
    r = cli("remove", *CLIPS[1:8], "--db", db)
    assert r.exit_code == 0, r.output
    assert (
        "note: the files of 7 of them are still there (01_03, 01_06, 02_04, 02_07, 03_02 and "
        "2 more): the next ingest of their folders adds them back"
    ) in r.output.splitlines(), r.output
    con = mocapdb.connect(db)
    try:
        report = ingest(con, [root / "data"])
    finally:
        con.close()
    assert sorted(report.ingested) == sorted(CLIPS[:8]) and not report.notes


def test_an_unknown_clip_id_removes_nothing(job):
    _, db = job
    before = all_rows(db)
    r = cli("remove", "02_01", "nope", "--db", db)
    assert r.exit_code == 1
    assert "Error: no clip 'nope' in the database (nothing was removed)" in r.stderr
    assert all_rows(db) == before


def test_remove_needs_clips_or_missing(job):
    _, db = job
    r = cli("remove", "--db", db)
    assert r.exit_code == 2 and "name the clips to remove, or pass --missing" in r.stderr


def test_a_removal_that_fails_midway_changes_nothing(job, monkeypatch):
    _, db = job
    statements = mocapdb.sql.load("remove.sql")
    st = statements["remove_clips"]
    # The deletes run, then the last statement fails: the transaction must undo them all.
    broken = dataclasses.replace(st, sql=st.sql.rstrip().rstrip(";") + ";\nSELECT error('boom');")
    monkeypatch.setitem(statements, "remove_clips", broken)
    before, files = all_rows(db), frames_files(db)
    r = cli("remove", "02_01", "03_02", "--db", db)
    assert r.exit_code == 1 and "boom" in r.stderr, r.output
    assert all_rows(db) == before and frames_files(db) == files


def test_removing_every_clip_leaves_an_empty_frames_view(tmp_path):
    for i in (1, 2):
        write_clip(tmp_path / "data", f"05_0{i}", n_frames=4, seed=i)
    db = tmp_path / "m.duckdb"
    con = mocapdb.connect(db)
    try:
        ingest(con, [tmp_path / "data"])
    finally:
        con.close()
    r = cli("remove", "05_01", "05_02", "--db", db)
    assert r.exit_code == 0, r.output
    con = mocapdb.connect(db)
    try:
        assert con.execute("SELECT count(*) FROM frames").fetchone() == (0,)
        assert con.execute("SELECT count(*) FROM clips").fetchone() == (0,)
        assert frames_files(db) == []
        assert ingest(con, [tmp_path / "data"]).ingested == ["05_01", "05_02"]
        assert con.execute("SELECT count(*) FROM frames").fetchone() == (8,)
    finally:
        con.close()


def test_an_ingest_names_only_gone_files_under_the_folders_it_walks(tmp_path):
    write_clip(tmp_path / "a", "05_01", n_frames=4, seed=1)
    write_clip(tmp_path / "b", "06_01", n_frames=4, seed=2)
    db = tmp_path / "m.duckdb"
    con = mocapdb.connect(db)
    try:
        ingest(con, [tmp_path / "a", tmp_path / "b"])
        (tmp_path / "b" / "amc" / "06_01.amc").unlink()
        assert ingest(con, [tmp_path / "a"]).notes == []  # b/ was not walked
        (note,) = ingest(con, [tmp_path / "b"]).notes
        assert note.startswith("1 stored clip whose file is gone: 06_01;"), note
    finally:
        con.close()


@pytest.mark.parametrize("how", ["unmounted", "emptied"])
def test_missing_refuses_clips_whose_whole_folder_is_gone(job, how):
    # An unmounted disk (the folder is missing) or a folder emptied by a copy in progress:
    # every file gone at once is not a deleted take, and removing would cost the labels.
    root, db = job
    amc = root / "data" / "amc"
    if how == "unmounted":
        amc.rename(root / "elsewhere")
    else:
        for f in amc.iterdir():
            f.unlink()
    before = all_rows(db)
    for args in (["--missing"], ["--missing", "--dry-run"]):
        r = cli("remove", *args, "--db", db)
        assert r.exit_code == 1, r.output
        assert f"the files of 13 clips are gone with their whole folder ({amc.resolve()}: " in (
            r.output
        ), r.output
        assert "Nothing was removed; `--gone-folders` removes them too" in r.output
        assert all_rows(db) == before

    r = cli("remove", "--missing", "--gone-folders", "--dry-run", "--db", db)
    assert r.exit_code == 0, r.output
    assert r.output.splitlines()[-1] == "would remove 13 clips" and all_rows(db) == before
    r = cli("remove", "--missing", "--gone-folders", "--db", db)
    assert r.exit_code == 0, r.output
    assert r.output.splitlines()[-1] == "removed 13 clips"
    assert all_rows(db)["clips"] == 0


def test_missing_with_a_vanished_folder_removes_nothing_elsewhere_either(job):
    # A take deleted beside other files, and a second folder gone whole: the refusal is for
    # the whole command (one transaction, as the user asked for both or neither).
    root, db = job
    other = root / "data" / "more"
    write_clip(other, "04_01", n_frames=60, seed=99)
    r = cli("ingest", other, "--db", db)
    assert r.exit_code == 0, r.output
    (root / "data" / "amc" / "03_05.amc").unlink()
    (other / "amc").rename(root / "away")
    before = all_rows(db)
    r = cli("remove", "--missing", "--db", db)
    assert r.exit_code == 1 and "the files of 1 clip are gone with their whole folder" in r.output
    assert all_rows(db) == before
    r = cli("remove", "03_05", "--db", db)  # named by id, the take goes
    assert r.exit_code == 0 and r.output.splitlines()[-1] == "removed 1 clip", r.output


def test_gone_folders_goes_with_missing(job):
    _, db = job
    r = cli("remove", "02_01", "--gone-folders", "--db", db)
    assert r.exit_code == 2 and "--gone-folders goes with --missing" in r.stderr


def test_a_model_still_reads_its_rig_once_its_training_clips_are_removed(job):
    # The rigs a per-bone model reads are stored with it (models.pose_layouts): taking out
    # every clip it was trained on must not leave it unable to label a new take of that rig.
    root, db = job
    r = cli("remove", *CLIPS, "--db", db)
    assert r.exit_code == 0 and r.output.splitlines()[-1] == "removed 13 clips", r.output
    write_clip(root / "new", "02_77", n_frames=60, seed=77)  # the same rig (its own ASF)
    r = cli("ingest", root / "new", "--db", db)
    assert r.exit_code == 0, r.output
    r = cli("label", "--db", db, "--model", "m")
    assert r.exit_code == 0, r.output
    assert "skipped" not in r.output, r.output
    con = duckdb.connect(str(db), read_only=True)
    try:
        rows = con.execute("SELECT clip_id FROM predictions WHERE model = 'm'").fetchall()
        layouts = con.execute("SELECT pose_layouts FROM models WHERE model = 'm'").fetchone()[0]
    finally:
        con.close()
    assert rows == [("02_77",)] and len(layouts) == 1


def test_a_model_row_without_stored_layouts_reads_its_stored_training_clips(job):
    # Databases from before the column: NULL, and the training clips still stored decide.
    _, db = job
    con = duckdb.connect(str(db))
    con.execute("UPDATE models SET pose_layouts = NULL")
    con.close()
    r = cli("label", "--db", db, "--model", "m")
    assert r.exit_code == 0 and "skipped" not in r.output, r.output


def test_a_reader_of_an_index_built_before_a_removal_finds_no_removed_clip(job):
    # The viewer reads the stored sub-clip index (read-only, no rebuild): the ranges of a
    # clip removed since it was built are left out, and the next ones take their places.
    from mocapdb.pipeline.search import find_subclips

    _, db = job
    with mocapdb.connect(db, read_only=True) as corpus:
        before = find_subclips(corpus, "02_01", limit=5, min_length=1)
    assert len(before) == 5, before
    gone = sorted({h.clip_id for h in before[:2]})
    r = cli("remove", *gone, "--db", db)
    assert r.exit_code == 0, r.output
    with mocapdb.connect(db, read_only=True) as corpus:
        after = find_subclips(corpus, "02_01", limit=5, min_length=1)
        everything = find_subclips(corpus, "02_01", limit=None, min_length=1)
    assert not {h.clip_id for h in after + everything} & set(gone)
    assert after == everything[:5] and len(after) == 5
    # The hits that stayed keep their order (the index itself is the one stored before).
    kept = [h for h in before if h.clip_id not in gone]
    assert after[: len(kept)] == kept
