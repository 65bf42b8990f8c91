from __future__ import annotations

import hashlib
import json
import pickle
from pathlib import Path

import duckdb
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import copy_db
from factories import write, write_clip

import mocapdb
from mocapdb.cli import main
from mocapdb.errors import MocapdbError, ModelError
from mocapdb.pipeline.evaluate import check_no_leak
from mocapdb.pipeline.label import label_clips
from mocapdb.pipeline.label_sets import import_labels
from mocapdb.pipeline.train import load_model, train_model


@pytest.fixture(scope="module")
def trained(real_db, data_dir, tmp_path_factory):
    db = copy_db(real_db, tmp_path_factory.mktemp("train"))
    con = mocapdb.connect(db)
    import_labels(con, data_dir / "cmu" / "labels.csv", label_column="category", source="cmu")
    result = train_model(con, "cmu-model", labels_source="cmu")
    cmu = [r[0] for r in con.execute("SELECT clip_id FROM clips WHERE corpus = 'cmu'").fetchall()]
    extra = [
        r[0]
        for r in con.execute(
            "SELECT clip_id FROM clips WHERE corpus = 'extra' ORDER BY clip_id LIMIT 10"
        ).fetchall()
    ]
    labelled = label_clips(con, "cmu-model", cmu + extra)
    con.close()
    return db, result, labelled


def test_model_row_and_codebooks(trained):
    db, result, _ = trained
    assert result.n_clips == 36 and len(result.classes) == 6
    con = mocapdb.connect(db)
    row = con.execute(
        "SELECT method, labels_source, len(training_clips), artifact_sha256, "
        "codebook_ids FROM models WHERE model = 'cmu-model'"
    ).fetchall()[0]
    assert row[:3] == ("improved", "cmu", 36) and len(row[3]) == 64
    # The model's trees are ordinary codebook sets: SQL can encode with them.
    for cb in row[4]:
        n = con.execute("SELECT count(*) FROM codebooks WHERE codebook_id = ?", [cb]).fetchall()
        assert n[0][0] > 0
    con.close()


def test_predictions_readable_by_a_plain_duckdb_client(trained):
    db, _, labelled = trained
    assert labelled.n_clips == 46
    plain = duckdb.connect(str(db), read_only=True)  # no mocapdb, no UDFs
    walks = plain.execute("""
        SELECT clip_id FROM predictions
        WHERE model = 'cmu-model' AND label = 'Walk' AND confidence > 0.5 ORDER BY clip_id
    """).fetchall()
    assert ("02_01",) in walks
    # Training-set fit: every labelled CMU clip predicted as its own label.
    agree = plain.execute("""
        SELECT avg((p.label = l.label)::INTEGER) FROM predictions p
        JOIN labels l ON l.clip_id = p.clip_id AND l.source = 'cmu'
        WHERE p.model = 'cmu-model'
    """).fetchall()[0][0]
    assert agree > 0.95
    n_scores = plain.execute("SELECT count(*) FROM scores WHERE model = 'cmu-model'").fetchall()[0][
        0
    ]
    assert n_scores == 46 * 6
    conf = plain.execute("SELECT min(confidence), max(confidence) FROM predictions").fetchall()
    assert 0 <= conf[0][0] <= conf[0][1] <= 1
    # Confidence separates the clips the model was trained on from unlabelled other motions.
    by_corpus = dict(
        plain.execute(
            "SELECT c.corpus, avg(p.confidence) FROM predictions p JOIN clips c USING (clip_id) "
            "GROUP BY 1"
        ).fetchall()
    )
    assert by_corpus["cmu"] > by_corpus["extra"]
    plain.close()


def test_relabel_replaces_rows(trained, tmp_path):
    db, _, _ = trained
    db2 = copy_db(db, tmp_path)
    con = mocapdb.connect(db2)
    label_clips(con, "cmu-model", ["02_01", "09_06"])
    assert con.execute("SELECT count(*) FROM predictions").fetchall() == [(46,)]
    con.close()


def test_tampered_artifact_is_refused(trained, tmp_path):
    db, _, _ = trained
    db2 = copy_db(db, tmp_path)
    models = tmp_path / (db.name + ".models")
    f = next(models.glob("cmu-model.*.skops"))
    f.write_bytes(f.read_bytes() + b"\0")
    con = mocapdb.connect(db2)
    with pytest.raises(ModelError, match="does not match its recorded sha256"):
        load_model(con, "cmu-model")
    with pytest.raises(ModelError, match="no model 'nope'"):
        load_model(con, "nope")
    con.close()


def test_leak_check():
    class Fake:
        fit_log_ = [("codebook", np.array(["a", "b"])), ("svm", np.array(["c"]))]

    check_no_leak(Fake(), ["x", "y"])
    with pytest.raises(MocapdbError, match="test clips reached a fit"):
        check_no_leak(Fake(), ["y", "c"])


def test_cli_evaluate_report(real_db, data_dir, tmp_path):
    db = str(copy_db(real_db, tmp_path))
    runner = CliRunner()
    r = runner.invoke(
        main,
        [
            "labels",
            "import",
            str(data_dir / "cmu" / "labels.csv"),
            "--db",
            db,
            "--label-column",
            "category",
            "--source",
            "cmu",
        ],
    )
    assert r.exit_code == 0, r.output
    out = tmp_path / "eval"
    r = runner.invoke(
        main,
        [
            "evaluate",
            "--db",
            db,
            "--protocol",
            "cv5",
            "--labels-source",
            "cmu",
            "--out",
            str(out),
            "-q",
        ],
    )
    assert r.exit_code == 0, r.output
    report = json.loads((out / "report.json").read_text())
    assert report["protocol"] == "cv5"
    methods = {m["method"]: m for m in report["results"]}
    assert {"default", "D", "C", "A-SL12", "B-PL04"} <= set(methods)
    for m in report["results"]:
        assert 0.0 <= m["accuracy"] <= 1.0 and m["n_test"] == 36
    assert methods["default"]["accuracy"] > 0.8
    assert (out / "confusion.png").read_bytes()[:4] == b"\x89PNG"
    assert "default" in r.output and "per class" in r.output


def test_clip_vectors_rank_like_the_model_and_in_plain_sql(trained, data_dir):
    """Labelling stores each clip's unit square-rooted histograms; similar_by_model ranks by
    their dot product, the same ranking a plain DuckDB client gets from list_dot_product,
    and an AMC file of a corpus clip finds that clip first with affinity 1."""
    from mocapdb.pipeline.search import similar_by_model

    db, _, _ = trained
    con = mocapdb.connect(db)
    try:
        n, norms = con.execute(
            "SELECT count(*), list(list_dot_product(vector, vector)) FROM clip_vectors "
            "WHERE model = 'cmu-model'"
        ).fetchall()[0]
        assert n == 46 and np.allclose(norms, 1.0, atol=1e-5)
        hits = similar_by_model(con, "cmu-model", "02_01", k=5)
        assert [h.rank for h in hits] == [1, 2, 3, 4, 5]
        assert all(h.clip_id != "02_01" for h in hits)
        assert all(a.affinity >= b.affinity for a, b in zip(hits, hits[1:], strict=False))
        mine = similar_by_model(con, "cmu-model", data_dir / "cmu" / "amc" / "02_01.amc", k=1)
        assert mine[0].clip_id == "02_01" and mine[0].affinity == pytest.approx(1.0, abs=1e-5)
        with pytest.raises(MocapdbError, match="neither a clip"):
            similar_by_model(con, "cmu-model", "no_such_clip")
        unlabelled = con.execute(
            "SELECT max(clip_id) FROM clips WHERE clip_id NOT IN "
            "(SELECT clip_id FROM clip_vectors WHERE model = 'cmu-model')"
        ).fetchone()[0]
        with pytest.raises(MocapdbError, match=f"clip '{unlabelled}' has no clip vector"):
            similar_by_model(con, "cmu-model", unlabelled)
    finally:
        con.close()
    plain = duckdb.connect(str(db), read_only=True)
    try:
        sql = plain.execute(
            """SELECT m.clip_id FROM clip_vectors q JOIN clip_vectors m USING (model)
               WHERE q.model = 'cmu-model' AND q.clip_id = '02_01' AND m.clip_id <> q.clip_id
               ORDER BY list_dot_product(q.vector, m.vector) DESC, m.clip_id LIMIT 5"""
        ).fetchall()
    finally:
        plain.close()
    assert [r[0] for r in sql] == [h.clip_id for h in hits]


# --- model files are data: a crafted artefact is refused and runs nothing -----------------


class _Payload:
    """Unpickling this creates ``marker``: what a malicious model file would do instead."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


def _plant(db, model, file_name, data):
    """Put ``data`` in the models folder as ``file_name`` and point the model's row at it
    with the matching sha256, as someone who can write the folder and the file could."""
    (db.parent / (db.name + ".models") / file_name).write_bytes(data)
    con = duckdb.connect(str(db))
    con.execute(
        "UPDATE models SET artifact_file = ?, artifact_sha256 = ? WHERE model = ?",
        [file_name, hashlib.sha256(data).hexdigest(), model],
    )
    con.close()


def test_a_file_of_another_rig_is_refused_by_a_per_bone_model(trained, data_dir):
    """A BVH trial of another rig, ranked against a model trained on the AMC clips' per-bone
    features, got neighbours (affinity 0.88) from numbers that mean nothing; it is refused as
    label and segment refuse such clips, from the CLI with one error line."""
    from mocapdb.pipeline.search import similar_by_model

    db, _, _ = trained
    bvh = data_dir / "bvh" / "cmu-iclone" / "06_12.bvh"
    con = mocapdb.connect(db)
    try:
        with pytest.raises(
            ModelError, match=r"06_12\.bvh: model 'cmu-model' was trained on other skeletons"
        ):
            similar_by_model(con, "cmu-model", bvh)
    finally:
        con.close()
    r = CliRunner().invoke(main, ["similar", str(bvh), "--db", str(db), "--model", "cmu-model"])
    assert r.exit_code == 1 and "trained on other skeletons" in r.output, r.output
    assert "Traceback" not in r.output


@pytest.mark.parametrize("file_name", ["cmu-model.0123456789abcdef.pkl", "cmu-model.evil.skops"])
def test_crafted_pickle_with_a_matching_sha256_is_refused_and_runs_no_code(
    trained, tmp_path, data_dir, file_name
):
    from mocapdb.pipeline.job import run_job
    from mocapdb.pipeline.search import similar_by_model

    db, _, _ = trained
    db2 = copy_db(db, tmp_path / "copy")
    marker = tmp_path / "pwned"
    data = pickle.dumps(_Payload(marker))
    # The payload is real: unpickling it does create the marker.
    pickle.loads(data)
    assert marker.exists()
    marker.unlink()
    _plant(db2, "cmu-model", file_name, data)
    expected = "older mocapdb as a pickle" if file_name.endswith(".pkl") else "not a mocapdb model"
    con = mocapdb.connect(db2)
    try:
        with pytest.raises(ModelError, match=expected):
            label_clips(con, "cmu-model", ["02_01"])
        with pytest.raises(ModelError, match=expected):
            similar_by_model(con, "cmu-model", data_dir / "cmu" / "amc" / "02_01.amc")
        with pytest.raises(ModelError, match=expected):
            run_job(con, [data_dir / "cmu"], "cmu-model")
    finally:
        con.close()
    r = CliRunner().invoke(main, ["label", "--db", str(db2), "--model", "cmu-model"])
    assert r.exit_code != 0 and expected in r.output
    assert not marker.exists()


def test_a_pickled_model_of_an_older_version_asks_to_retrain(trained, tmp_path):
    db, _, _ = trained
    db2 = copy_db(db, tmp_path / "copy")
    _plant(db2, "cmu-model", "cmu-model.0011223344556677.pkl", b"\x80\x04N.")
    con = mocapdb.connect(db2)
    try:
        with pytest.raises(ModelError, match=r"re-train it with `mocapdb train` --model cmu-model"):
            load_model(con, "cmu-model")
    finally:
        con.close()


def test_model_row_shows_its_threshold_and_calibration(trained):
    db, _, _ = trained
    plain = duckdb.connect(str(db), read_only=True)
    try:
        threshold, calibration, n_unknown, n_best = plain.execute(
            """SELECT m.novelty_threshold, m.calibration,
                      count(*) FILTER (WHERE p.label = 'unknown'),
                      count(*) FILTER (WHERE p.best_label IS NOT NULL)
               FROM models m JOIN predictions p USING (model)
               WHERE m.model = 'cmu-model' GROUP BY ALL"""
        ).fetchall()[0]
    finally:
        plain.close()
    cal = json.loads(calibration)
    assert cal["confidence"]["method"] == "platt" and cal["novelty"]["threshold"] == threshold
    assert 0 <= cal["novelty"]["simulation"]["known_kept"] <= 1
    assert n_best == 46 and 0 <= n_unknown < 46
    # Two views (CMU skeletons have every joint the portable features pose): the stored
    # rule sums both views' terms, and each clip's decision is its novelty against it.
    assert cal["novelty"]["rule"].startswith("weighted sum") and len(cal["novelty"]["center"]) >= 6
    plain = duckdb.connect(str(db), read_only=True)
    try:
        reps, disagree = plain.execute(
            """SELECT any_value(m.representations),
                      count(*) FILTER (WHERE (p.label = 'unknown') != (p.novelty > m.novelty_threshold))
               FROM models m JOIN predictions p USING (model) WHERE m.model = 'cmu-model'"""
        ).fetchall()[0]
    finally:
        plain.close()
    assert "portable+center" in reps and disagree == 0


@pytest.fixture
def small_db(tmp_path):
    """Six synthetic clips of two classes, ingested and labelled (source 'two')."""
    rows = []
    for i in range(1, 7):
        write_clip(tmp_path / "data", f"0{i % 3 + 1}_0{i}", n_frames=60, seed=i)
        rows.append(f"0{i % 3 + 1}_0{i},{'walk' if i % 2 else 'run'}\n")
    db = str(tmp_path / "m.duckdb")
    assert CliRunner().invoke(main, ["ingest", str(tmp_path / "data"), "--db", db]).exit_code == 0
    csv = write(tmp_path / "two.csv", "clip_id,class\n" + "".join(rows))
    assert CliRunner().invoke(main, ["labels", "import", str(csv), "--db", db]).exit_code == 0
    return db


def _codebook_state(db, codebook_id):
    con = duckdb.connect(db, read_only=True)
    try:
        return con.execute(
            "SELECT (SELECT created_at FROM codebook_sets WHERE codebook_id = $1),"
            " (SELECT count(*) FROM frame_codes WHERE codebook_id = $1)",
            [codebook_id],
        ).fetchone()
    finally:
        con.close()


def _assert_refused(db, r, message, codebook_id, before):
    """``r`` ended with ``message`` alone on stderr, exit 1, the user's set as it was and no
    model stored."""
    assert r.exit_code == 1, r.output
    assert r.stderr.strip().splitlines() == [message]
    assert _codebook_state(db, codebook_id) == before
    r = CliRunner().invoke(main, ["query", "--db", db, "SELECT count(*) FROM models"])
    assert r.output.split("\n")[2].strip() == "0"


def test_train_refuses_to_replace_a_users_codebook_named_like_its_trees(small_db, monkeypatch):
    # A user's own set named as model x's first pose tree would be (x:pose0): training x
    # replaced it, and dropped what was encoded with it.
    fit = ["codebook", "fit", "--db", small_db, "--codebook", "x:pose0", "--levels", "2", "-q"]
    assert CliRunner().invoke(main, fit).exit_code == 0
    r = CliRunner().invoke(main, ["encode", "--db", small_db, "--codebook", "x:pose0", "-q"])
    assert r.exit_code == 0, r.output
    before = _codebook_state(small_db, "x:pose0")
    assert before[1] > 0

    def no_fit(task):
        raise AssertionError("the refusal must come before any fitting")

    with monkeypatch.context() as m:
        m.setattr("mocapdb.pipeline.train.fit_task", no_fit)
        r = CliRunner().invoke(main, ["train", "--db", small_db, "--model", "x"])
    assert isinstance(r.exception, SystemExit), repr(r.exception)
    message = (
        "Error: codebook 'x:pose0' exists and is a codebook of your own: training model 'x' "
        "would replace it (a model stores its trees as <model>:pose0, <model>:velocity0, ...); "
        "pick another --model name, or drop it: mocapdb codebook drop x:pose0"
    )
    _assert_refused(small_db, r, message, "x:pose0", before)
    # The way out the message names: the set and what was encoded with it go, then x trains.
    r = CliRunner().invoke(main, ["codebook", "drop", "x:pose0", "--db", small_db])
    assert r.exit_code == 0 and r.output == "dropped codebook x:pose0\n", r.output
    assert _codebook_state(small_db, "x:pose0") == (None, 0)
    r = CliRunner().invoke(main, ["train", "--db", small_db, "--model", "x"])
    assert r.exit_code == 0, r.output
    # Now x's own: dropping it alone is refused, and a missing set is an error.
    r = CliRunner().invoke(main, ["codebook", "drop", "x:pose0", "--db", small_db])
    assert r.exit_code == 1 and "belongs to model 'x', which encodes with it" in r.stderr
    r = CliRunner().invoke(main, ["codebook", "drop", "nope", "--db", small_db])
    assert r.exit_code == 1 and "nope" in r.stderr, r.stderr


def test_the_job_refuses_to_take_a_users_codebook_for_a_new_models_strings(small_db):
    # The job fits <model>:strings for a new model only if it is missing: a user's own set
    # of that name was silently taken for it.
    folder = Path(small_db).parent
    fit = ["codebook", "fit", "--db", small_db, "--codebook", "z:strings", "--levels", "2", "-q"]
    assert CliRunner().invoke(main, fit).exit_code == 0
    before = _codebook_state(small_db, "z:strings")
    run = ["run", str(folder / "data"), "--db", small_db, "--model", "z", "-q"]
    r = CliRunner().invoke(main, [*run, "--labels", str(folder / "two.csv")])
    message = (
        "Error: codebook 'z:strings' exists and is a codebook of your own: the job would take "
        "it for model 'z''s string codebook (it fits <model>:strings for a new model); pick "
        "another --model name, or drop it: mocapdb codebook drop z:strings"
    )
    _assert_refused(small_db, r, message, "z:strings", before)


def test_retraining_a_model_replaces_its_own_codebooks(small_db):
    train = ["train", "--db", small_db, "--model", "y"]
    r = CliRunner().invoke(main, train)
    assert r.exit_code == 0, r.output
    trees = _codebook_ids(small_db)
    assert trees[:2] == ["y:pose0", "y:pose1"] and len(trees) == 6  # 3 sets of 2 streams
    first = _codebook_state(small_db, "y:pose0")
    r = CliRunner().invoke(main, train)
    assert r.exit_code == 0, r.output
    assert _codebook_state(small_db, "y:pose0")[0] > first[0]
    # Another method's trees replace the old ones, which go: left behind, nothing would own
    # them, and training y with the first method again would take them for a user's own.
    for method, codebooks in (("D", ["y:strings"]), ("improved", trees)):
        r = CliRunner().invoke(main, [*train, "--method", method])
        assert r.exit_code == 0, r.output
        assert _codebook_ids(small_db) == codebooks


def _codebook_ids(db):
    con = duckdb.connect(db, read_only=True)
    try:
        rows = con.execute("SELECT codebook_id FROM codebook_sets ORDER BY 1").fetchall()
        return [i for (i,) in rows]
    finally:
        con.close()
