"""The scheduled job: idempotent, resumable after kill -9, one run at a time."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from processes import kill_when, line_starting

import mocapdb
from mocapdb import sql


def job_cmd(data_dir, db):
    return [
        sys.executable,
        "-m",
        "mocapdb",
        "run",
        str(data_dir / "cmu"),
        "--db",
        str(db),
        "--model",
        "cmu",
        "--labels",
        str(data_dir / "cmu" / "labels.csv"),
        "--label-column",
        "category",
        "--labels-source",
        "cmu",
        "-q",
    ]


def job_counts(db):
    con = mocapdb.connect(db)
    try:
        return con.execute("""
            SELECT (SELECT count(*) FROM clips), (SELECT count(*) FROM predictions),
                   (SELECT count(DISTINCT clip_id) FROM predictions),
                   (SELECT count(*) FROM motion_strings WHERE level = 12),
                   (SELECT count(*) FROM neighbors), (SELECT count(*) FROM models),
                   (SELECT max(len(texts)) FROM subclip_index WHERE name = 'clip_ids'),
                   (SELECT count(DISTINCT clip_id) FROM segments)
                       = (SELECT count(*) FROM clips WHERE n_frames / fps > 10)
        """).fetchall()[0]
    finally:
        con.close()


@pytest.mark.slow
def test_kill_minus_9_then_rerun_completes(data_dir, tmp_path):
    db = tmp_path / "job.duckdb"
    states = []
    # Killed once after its ingest step, once after training: at random moments past the
    # evidence that the job got there (step lines on stderr, printed without -q).
    cmd = [a for a in job_cmd(data_dir, db) if a != "-q"]
    for seed, step in enumerate(("ingest:", "train:")):
        killed, lines = kill_when(cmd, line_starting(step), extra_s=1.0, seed=seed)
        assert killed, f"the job ended before it could be killed: {lines[-3:]}"
        states.append(job_counts(db))  # the database opens after every kill
    assert states[0] != (105, 105, 105, 105, 1050, 2, 105, True)
    done = subprocess.run(job_cmd(data_dir, db), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    # 105 clips (36 labelled + 69 extra), each predicted once, one string, 10 neighbours;
    # two models: the classifier and its range classifier for segmentation.
    assert job_counts(db) == (105, 105, 105, 105, 1050, 2, 105, True)
    again = subprocess.run(job_cmd(data_dir, db), capture_output=True, text=True)
    assert again.returncode == 0
    assert "ingested 0, replaced 0, unchanged 105" in again.stdout
    assert (
        "encode: nothing new; label: nothing new; neighbors: up to date; sub-clip index: up to date"
        in again.stdout
    )
    assert "not imported" not in again.stdout  # the model's own labels: nothing to say
    # The model's own source with other labels: not imported (the job trains a missing
    # model only), and said, where it used to say nothing.
    rows = (data_dir / "cmu" / "labels.csv").read_text().splitlines()
    header = rows[0].split(",")
    col = header.index("category")
    edited = [rows[0], *rows[2:]]  # the first labelled clip removed
    cells = edited[1].split(",")
    cells[col] = "somethingelse"  # and another one's label changed
    edited[1] = ",".join(cells)
    changed_csv = tmp_path / "changed.csv"
    changed_csv.write_text("\n".join(edited) + "\n")
    changed = job_cmd(data_dir, db)
    changed[changed.index("--labels") + 1] = str(changed_csv)
    said = subprocess.run(changed, capture_output=True, text=True)
    assert said.returncode == 0, said.stderr
    assert (
        "labels: changed.csv differs from source 'cmu', which model 'cmu' was trained on "
        "(clips: 1 removed, 1 changed); not imported, the model is unchanged"
    ) in said.stdout
    other = job_cmd(data_dir, db)
    other[other.index("--labels-source") + 1] = "newer"  # ignored without a word, before
    said = subprocess.run(other, capture_output=True, text=True)
    assert said.returncode == 0
    assert "labels.csv (source 'newer') not imported: model 'cmu' exists" in said.stdout
    con = mocapdb.connect(db)
    long = con.execute("SELECT count(*) FROM clips WHERE n_frames / fps > 10").fetchall()[0][0]
    assert long > 0  # the mixed CMU clips (13_30, 14_06, ...) were segmented
    gaps = con.execute("""
        SELECT count(*) FROM (SELECT clip_id, first_frame,
               lag(last_frame) OVER (PARTITION BY clip_id ORDER BY first_frame) AS prev_last
               FROM segments) WHERE prev_last IS NOT NULL AND first_frame <> prev_last + 1
    """).fetchall()[0][0]
    assert gaps == 0  # segments tile each clip
    con.close()
    assert job_counts(db) == (105, 105, 105, 105, 1050, 2, 105, True)


def test_second_concurrent_run_exits_at_once(data_dir, tmp_path):
    db = tmp_path / "job.duckdb"
    cmd = [a for a in job_cmd(data_dir, db) if a != "-q"]
    first = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        # Evidence that the first run holds the database: its first step line.
        assert first.stderr.readline().startswith(("ingest:", "failed:"))
        t = time.perf_counter()
        second = subprocess.run(job_cmd(data_dir, db), capture_output=True, text=True)
        assert second.returncode == 1
        assert "locked by another process" in second.stderr
        assert time.perf_counter() - t < 10
    finally:
        first.kill()
        first.wait()


@pytest.mark.slow
def test_every_example_query_the_job_prints_has_rows(data_dir, tmp_path):
    """The example queries a run prints after its summary each show rows, also when the
    corpus holds clips the model skips: a BVH trial of another rig (its id, 01_01.bvh, sorts
    first) has no motion strings, and the neighbours example used to pick it and print an
    empty table."""
    corpus = tmp_path / "corpus"
    # Links to the files (the scanner does not follow a linked folder): the CMU clips of the
    # paper's list with their skeletons, three squats of HDM05's actor mm (the clip-vector
    # example's query) and one BVH trial.
    links = [("cmu", "amc", "*.amc"), ("cmu", "asf", "*.asf")]
    links += [("hdm05", "amc", "HDM_mm_squat1Reps_03*.amc"), ("hdm05", "asf", "HDM_mm.asf")]
    for source, sub, pattern in links:
        (corpus / source / sub).mkdir(parents=True, exist_ok=True)
        for f in sorted((data_dir / source / sub).glob(pattern)):
            (corpus / source / sub / f.name).symlink_to(f)
    (corpus / "bvh").mkdir()
    (corpus / "bvh" / "01_01.bvh").symlink_to(data_dir / "bvh" / "cmu-iclone" / "01_01.bvh")
    db = tmp_path / "mocap.duckdb"
    cmd = job_cmd(data_dir, db)
    cmd[cmd.index(str(data_dir / "cmu"))] = str(corpus)
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    con = mocapdb.connect(db, read_only=True)
    try:
        assert con.execute("SELECT min(clip_id) FROM clips").fetchall() == [("01_01.bvh",)]
        for name, st in sql.load("examples.sql").items():
            rows = st.run(con.con, {"model": "cmu"}).num_rows
            # Other clips like a part of the longest one: none in this small corpus (on
            # the README's whole corpus, 5).
            assert rows or name == "where_a_motion_occurs", name
    finally:
        con.close()
