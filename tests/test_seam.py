"""Ingest, encode and label through the executor seam: serial, two local processes, a
Dask LocalCluster of two workers and a real Dask scheduler with two worker processes give
the same tables, byte for byte, on a small real corpus
(HDM05 and CMU clips, BVH files) and on synthetic files that exercise the ingest's rules
(a new subject's bone order, bad files, a clip id met twice, re-runs)."""

from __future__ import annotations

import hashlib

import pytest
from dask_cluster import scheduler_with_two_workers
from factories import SkeletonSpec, amc_text, random_frames, write, write_clip

import mocapdb
from mocapdb.pipeline.encode import encode_clips
from mocapdb.pipeline.executors import Executor, ExecutorSpec
from mocapdb.pipeline.ingest import ingest
from mocapdb.pipeline.label import label_clips
from mocapdb.pipeline.label_sets import import_labels
from mocapdb.pipeline.train import train_model

KINDS = {
    "serial": ExecutorSpec("serial"),
    "processes": ExecutorSpec("processes", workers=2),
    "dask": ExecutorSpec("dask", workers=2),
}


@pytest.fixture(scope="module")
def executors(tmp_path_factory):
    """One started executor of each kind, shared by the module's tests (a cluster takes
    seconds to start): serial, two processes, a LocalCluster, and a real scheduler with two
    workers that the driver reaches by address, as on a lab's cluster."""
    pytest.importorskip("distributed")
    with scheduler_with_two_workers(tmp_path_factory.mktemp("dask")) as address:
        specs = KINDS | {"scheduler": ExecutorSpec("dask", scheduler=address)}
        started = {k: Executor(spec).__enter__() for k, spec in specs.items()}
        yield started
        for ex in started.values():
            ex.__exit__(None, None, None)


def small_corpus(data_dir):
    hdm = data_dir / "hdm05" / "amc"
    files = [
        *sorted(hdm.glob("HDM_bd_*_00[12]_120.amc"))[:4],
        *sorted(hdm.glob("HDM_mm_*_02[01]_120.amc"))[:2],
        *sorted((data_dir / "cmu" / "amc").glob("[01][2-9]_*.amc"))[:6],
        data_dir / "bvh" / "cmu-iclone" / "01_01.bvh",
        data_dir / "bvh" / "cmu-iclone" / "02_01.bvh",
    ]
    assert len(files) == 14 and all(f.is_file() for f in files)
    return files


def quoted(cols) -> str:
    return ", ".join('"' + c + '"' for c in cols)


def tables(con) -> dict:
    """Every table an ingest writes, without its timestamps, and the staged files' bytes."""
    out = {}
    for name, order in [
        ("clips", "clip_id"),
        ("skeletons", "subject"),
        ("skeleton_bones", "subject, bone"),
        ("skeleton_dofs", "subject, ordinal"),
        ("ingest_failures", "source_path"),
    ]:
        cols = [
            r[0]
            for r in con.execute(f"DESCRIBE {name}").fetchall()
            if r[0] not in ("ingested_at", "failed_at", "recorded_at") and "TIMESTAMP" not in r[1]
        ]
        out[name] = con.execute(f"SELECT {quoted(cols)} FROM {name} ORDER BY {order}").fetchall()
    out["bone_order"] = dict(con.execute("SELECT subject, bone_order FROM skeletons").fetchall())
    out["files"] = {
        rel: hashlib.sha256((con.frames_dir / rel).read_bytes()).hexdigest()
        for (rel,) in con.execute("SELECT frames_file FROM clips").fetchall()
    }
    return out


def ingest_with(tmp_path, kind, executors, paths, **kw):
    con = mocapdb.connect(tmp_path / kind / "m.duckdb")
    try:
        report = ingest(con, paths, executor=executors[kind], **kw)
        return report, tables(con)
    finally:
        con.close()


def test_a_real_corpus_ingests_to_the_same_tables_on_every_executor(tmp_path, data_dir, executors):
    files = small_corpus(data_dir)
    got = {k: ingest_with(tmp_path, k, executors, files) for k in executors}
    report, serial = got["serial"]
    assert report.ok and len(report.ingested) == 14, report.failed
    subjects = set(serial["bone_order"])
    assert subjects >= {"bd", "mm", "02", "07"}, subjects
    assert sum(s.startswith("bvh-") for s in subjects) >= 1, subjects
    for kind in ("processes", "dask", "scheduler"):
        r, t = got[kind]
        assert (r.ingested, r.failed, r.frames) == (report.ingested, [], report.frames)
        assert t == serial, kind


def rule_files(folder):
    """Synthetic subject 05: its first file is broken, its second lists bones in reverse
    (it decides the subject's order), its third in ASF order (laid out in the decided one);
    a second folder holds another 05_03 (refused in the same run, a replacement in another); subject 06 has a frame over
    the limit of 8 frames."""
    spec = SkeletonSpec()
    write_clip(folder / "a", "05_01", n_frames=4, seed=1)
    write(folder / "a" / "amc" / "05_01.amc", "#!OML:ASF x\n:FULLY-SPECIFIED\n1\nroot 1 2\n")
    rev = spec.amc_order()[::-1]
    write(
        folder / "a" / "amc" / "05_02.amc",
        amc_text(spec, random_frames(spec, 6, seed=2), order=rev),
    )
    write_clip(folder / "a", "05_03", n_frames=5, seed=3)
    write_clip(folder / "b", "05_03", n_frames=7, seed=4)
    write_clip(folder / "a", "06_01", n_frames=12, seed=5)
    write_clip(folder / "a", "06_02", n_frames=3, seed=6)
    return [folder / "a", folder / "b"]


def test_the_ingest_rules_hold_on_every_executor(tmp_path, executors):
    from mocapdb.ingest.limits import ReadLimits

    paths = rule_files(tmp_path / "data")
    limits = ReadLimits(max_frames=8)
    got = {}
    for kind in executors:
        report, t = ingest_with(tmp_path, kind, executors, paths, limits=limits)
        got[kind] = ([sorted(x) for x in (report.ingested, report.replaced)], report.failed, t)
    (ingested, replaced), failed, serial = got["serial"]
    assert ingested == ["05_02", "05_03", "06_02"] and replaced == []
    reasons = sorted(f"{p.rsplit('/', 1)[-1]}: {m}" for p, _, m in failed)
    assert reasons[0].startswith("05_01.amc") and "is also the file" in reasons[1]
    assert "more than 8 frames" in reasons[2] and len(reasons) == 3
    assert serial["bone_order"]["05"] == SkeletonSpec().amc_order()[::-1]
    for kind in ("processes", "dask", "scheduler"):
        assert got[kind] == got["serial"], kind


def test_a_rerun_on_processes_changes_nothing_and_replace_still_works(tmp_path, executors):
    paths = rule_files(tmp_path / "data")
    con = mocapdb.connect(tmp_path / "m.duckdb")
    try:
        ex = executors["processes"]
        first = ingest(con, paths, executor=ex)
        before = tables(con)
        again = ingest(con, paths, executor=ex)
        assert sorted(again.unchanged) == sorted(first.ingested) and not again.ingested
        assert tables(con)["clips"] == before["clips"]
        r = ingest(con, [paths[1]], executor=ex, replace=True)
        assert r.replaced == ["05_03"] and r.ok
        n = con.execute("SELECT n_frames FROM clips WHERE clip_id = '05_03'").fetchall()
        assert n == [(7,)]
    finally:
        con.close()


@pytest.fixture(scope="module")
def labelled_db(tmp_path_factory, data_dir):
    """The CMU corpus with a model trained on its labels (codebooks of its own too)."""
    db = tmp_path_factory.mktemp("seam") / "cmu.duckdb"
    con = mocapdb.connect(db)
    assert ingest(con, [data_dir / "cmu"]).ok
    import_labels(con, data_dir / "cmu" / "labels.csv", label_column="category", source="cmu")
    train_model(con, "m", labels_source="cmu")
    con.close()
    return db


ENCODED = [
    ("frame_codes", "clip_id, part, frame"),
    ("motion_strings", "clip_id, part, level"),
    ("pose_histograms", "clip_id, part, level, code"),
]
LABELLED = [
    ("predictions", "clip_id"),
    ("scores", "clip_id, method, label"),
    ("clip_vectors", "clip_id"),
]


def snapshot(con, which, model_or_codebook) -> dict:
    key = "codebook_id" if which is ENCODED else "model"
    out = {}
    for name, order in which:
        cols = [r[0] for r in con.execute(f"DESCRIBE {name}").fetchall() if "TIMESTAMP" not in r[1]]
        out[name] = con.execute(
            f"SELECT {quoted(cols)} FROM {name} WHERE {key} = ? ORDER BY {order}",
            [model_or_codebook],
        ).fetchall()
    return out


def test_encode_and_label_give_the_same_rows_on_every_executor(labelled_db, executors):
    con = mocapdb.connect(labelled_db)
    try:
        codebook = con.execute(
            "SELECT codebook_id FROM codebook_sets WHERE codebook_id LIKE 'm:%' ORDER BY 1"
        ).fetchall()[0][0]
        clips = [r[0] for r in con.execute("SELECT clip_id FROM clips ORDER BY 1").fetchall()]
        got = {}
        for kind, ex in executors.items():
            rep = encode_clips(con, codebook, clips, executor=ex, histogram_levels=[1, 4])
            lr = label_clips(con, "m", clips, executor=ex, batch=40)
            assert rep.clips == lr.n_clips == len(clips)
            got[kind] = (
                snapshot(con, ENCODED, codebook),
                snapshot(con, LABELLED, "m"),
                lr.counts,
            )
        serial = got["serial"]
        n_parts = con.execute(
            "SELECT len(parts) FROM codebook_sets WHERE codebook_id = ?", [codebook]
        ).fetchall()[0][0]
        n_frames = con.execute("SELECT sum(n_frames) FROM clips").fetchall()[0][0]
        assert len(serial[0]["frame_codes"]) == n_parts * n_frames
        assert len(serial[1]["predictions"]) == len(clips)
        for kind in ("processes", "dask", "scheduler"):
            assert got[kind] == serial, kind
    finally:
        con.close()


def test_codes_and_strings_from_workers_equal_the_sql_path(labelled_db):
    """The tasks encode with the kernel and collapse runs in numpy; the tsvq_encode SQL
    function over the same vectors, and the insert_strings SQL over the same codes, agree."""
    import pyarrow as pa

    from mocapdb.kernels.features import Representation
    from mocapdb.pipeline.codebooks import codebook_set, part_columns
    from mocapdb.pipeline.frames import iter_clip_features

    con = mocapdb.connect(labelled_db)
    try:
        codebook = con.execute(
            "SELECT codebook_id FROM codebook_sets WHERE codebook_id LIKE 'm:%' ORDER BY 1"
        ).fetchall()[0][0]
        clips = ["02_01", "131_02"]
        cb = codebook_set(con, codebook)
        encode_clips(con, codebook, clips, string_parts=cb["parts"], histogram_levels=[2])
        rep = Representation.parse(cb["representation"])
        _, X, col_parts = next(iter_clip_features(con, clips[:1], rep))
        for part in cb["parts"]:
            V = X[:, part_columns(col_parts, part)].astype("float32").tolist()
            want = con.execute(
                "SELECT tsvq_encode(?, ?, v::FLOAT[]) FROM unnest(?) AS t(v)",
                [codebook, part, V],
            ).fetchall()
            got = con.execute(
                "SELECT code FROM frame_codes WHERE codebook_id = ? AND part = ? "
                "AND clip_id = ? ORDER BY frame",
                [codebook, part, clips[0]],
            ).fetchall()
            assert got == want, part
        strings = "SELECT * FROM motion_strings WHERE codebook_id = ? ORDER BY ALL"
        from_tasks = con.execute(strings, [codebook]).fetchall()
        assert len(from_tasks) == 2 * len(cb["parts"]) * cb["depth"]
        ids = pa.table({"clip_id": clips})
        with con.staged(staged_clip_ids=ids), con.transaction():
            con.execute("DELETE FROM motion_strings WHERE codebook_id = ?", [codebook])
            levels = list(range(1, cb["depth"] + 1))
            con.q.encode.insert_strings(codebook_id=codebook, levels=levels, parts=cb["parts"])
        assert con.execute(strings, [codebook]).fetchall() == from_tasks
    finally:
        con.close()


@pytest.mark.parametrize("command", ["ingest", "encode", "label"])
def test_the_commands_check_their_executor_flags(tmp_path, command):
    from click.testing import CliRunner

    from mocapdb.cli import main

    args = {
        "ingest": ["ingest", str(tmp_path)],
        "encode": ["encode", "--codebook", "c"],
        "label": ["label", "--model", "m"],
    }[command]
    db = ["--db", str(tmp_path / "x.duckdb")]
    r = CliRunner().invoke(main, [*args, *db, "--executor", "threads"])
    assert r.exit_code == 2 and "'threads' is not one of" in r.output, r.output
    r = CliRunner().invoke(main, [*args, *db, "--workers", "0"])
    assert r.exit_code == 2 and "x>=1" in r.output, r.output


def test_ingest_from_the_command_line_on_two_processes(tmp_path):
    from click.testing import CliRunner

    from mocapdb.cli import main

    for i in range(1, 4):
        write_clip(tmp_path / "data", f"05_0{i}", n_frames=4, seed=i)
    db = str(tmp_path / "m.duckdb")
    args = ["ingest", str(tmp_path / "data"), "--db", db, "--workers", "2", "-q"]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0 and "ingested 3," in r.output, r.output
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0 and "unchanged 3," in r.output, r.output
