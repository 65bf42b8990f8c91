"""Bad invocations, tried as a new user would: each ends with one line on stderr and a
non-zero exit, never a traceback, and changes nothing it should not. A Ctrl-C ends the
same way, with click's "Aborted!"."""

from __future__ import annotations

import subprocess
import sys

import click
import duckdb
import pytest
from click.testing import CliRunner
from factories import SMALL_BONES, SkeletonSpec, write, write_clip
from processes import sigint_default

import mocapdb
from mocapdb.cli import main
from mocapdb.cli.app import library_errors
from mocapdb.errors import MocapdbError


@pytest.fixture(scope="module")
def corpus_db(tmp_path_factory):
    """A small synthetic corpus, ingested, labelled with one class, a codebook, encoded."""
    root = tmp_path_factory.mktemp("cli_errors")
    data = root / "data"
    for i in range(1, 5):
        write_clip(data, f"05_0{i}", n_frames=40, seed=i)
    # The same clip names under another skeleton with fewer bones (another DOF layout).
    other = SkeletonSpec(bones=SMALL_BONES[:5])
    write_clip(root / "other", "77_01", spec=other, n_frames=20, seed=9)
    db = str(root / "m.duckdb")
    runner = CliRunner()
    assert runner.invoke(main, ["ingest", str(data), "--db", db]).exit_code == 0
    csv = write(root / "one.csv", "clip_id,class\n05_01,walk\n05_02,walk\n05_03,walk\n")
    assert runner.invoke(main, ["labels", "import", str(csv), "--db", db]).exit_code == 0
    r = runner.invoke(
        main, ["codebook", "fit", "--db", db, "--codebook", "cb", "--levels", "4", "-q"]
    )
    assert r.exit_code == 0, r.output
    r = runner.invoke(main, ["encode", "--db", db, "--codebook", "cb", "-q"])
    assert r.exit_code == 0, r.output
    loop = root / "loop.amc"
    loop.symlink_to(loop)
    return {"db": db, "root": root, "other": root / "other" / "amc" / "77_01.amc", "loop": loop}


BAD = {
    "unknown representation": (
        ["codebook", "fit", "--codebook", "x", "--representation", "bogus"],
        "unknown token 'bogus'",
    ),
    "codebook too deep": (["codebook", "fit", "--codebook", "x", "--levels", "31"], "31"),
    "a part twice": (
        ["codebook", "fit", "--codebook", "x", "--parts", "full,torso,full"],
        "'parts' must be one or more distinct parts of full, torso",
    ),
    "no parts": (["codebook", "fit", "--codebook", "x", "--parts", ""], "'parts' must be"),
    "an empty codebook id": (["codebook", "fit", "--codebook", "", "--levels", "2"], "'codebook'"),
    "a codebook id that leaves its folder": (
        ["codebook", "fit", "--codebook", "../../evilcb", "--levels", "2"],
        "'codebook' must be",
    ),
    "backwards frame range": (
        ["subclip", "05_01", "--codebook", "cb", "--level", "4", "--frames", "30-10"],
        "first <= last",
    ),
    "frame range 0-0": (
        ["subclip", "05_01", "--codebook", "cb", "--level", "4", "--frames", "0-0"],
        "both >= 1",
    ),
    "frame range past the end": (
        ["subclip", "05_01", "--codebook", "cb", "--level", "4", "--frames", "10-400"],
        "which has frames 1-40",
    ),
    "missing clip": (
        ["similar", "NOPE", "--codebook", "cb", "--level", "4"],
        "neither a clip of the corpus nor an AMC or BVH file",
    ),
    "missing clip for subclip": (
        ["subclip", "NOPE", "--codebook", "cb", "--level", "4"],
        "neither a clip of the corpus nor an AMC or BVH file",
    ),
    "labels of a single class": (
        ["train", "--model", "m1", "--labels-source", "one"],
        "at least 2 classes",
    ),
    "a model name that leaves its folder": (
        ["train", "--model", "../../x", "--labels-source", "one"],
        "'model' must be",
    ),
    "unknown model": (["label", "--model", "nope"], "no model 'nope'"),
    "string level past the codebook": (
        ["encode", "--codebook", "cb", "--string-levels", "9"],
        "levels must be in [1, 4]",
    ),
    "histogram level 0": (
        ["encode", "--codebook", "cb", "--histogram-levels", "0"],
        "levels must be in [1, 4]",
    ),
    "backwards level range": (
        ["encode", "--codebook", "cb", "--string-levels", "3-1"],
        "runs backwards",
    ),
    "unknown codebook": (["encode", "--codebook", "nope"], "codebook 'nope' does not exist"),
    "a clips query that writes": (
        [
            "encode",
            "--codebook",
            "cb",
            "--clips-query",
            "SELECT 1 AS clip_id); DROP TABLE labels; --",
        ],
        "",
    ),
    "a clips query of two statements": (
        ["label", "--model", "x", "--clips-query", "SELECT 'a' AS clip_id; DROP TABLE labels"],
        "must be one SELECT query",
    ),
    "plot into a missing folder": (
        ["plot", "strings", "05_01", "--codebook", "cb", "--out", "/nonexistent/x.png"],
        "cannot write /nonexistent/x.png",
    ),
    "empty query": (["query", ""], "the SQL statement is empty"),
    "an empty clip list": (["label", "--model", "x", "--clips", ""], "at least one clip id"),
    "repeated seeds": (["evaluate", "--protocol", "cv5", "--seeds", "3,3"], "distinct integers"),
    "a negative seed": (["evaluate", "--protocol", "cv5", "--seeds", "3,-1"], "distinct integers"),
    "an out folder under a file": (
        ["evaluate", "--protocol", "cv5", "--out", "/etc/passwd/report"],
        "/etc/passwd is not a folder",
    ),
    "a scheduler without dask": (
        ["label", "--model", "x", "--executor", "serial", "--scheduler", "tcp://127.0.0.1:1"],
        "is a Dask scheduler's address: use --executor dask",
    ),
    "query that writes": (["query", "DROP TABLE labels"], "read-only"),
    "two query statements": (
        ["query", "SELECT 1; SELECT 2"],
        "expected one SQL statement, got 2 (SELECT, SELECT)",
    ),
    "a query of semicolons only": (["query", " ; ; "], "expected one SQL statement, got none"),
    "bad seeds": (["evaluate", "--protocol", "cv5", "--seeds", "a,b"], "comma-separated integers"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_invocation_is_one_clean_line(corpus_db, case):
    args, expected = BAD[case]
    r = CliRunner().invoke(main, [*args, "--db", corpus_db["db"]])
    assert r.exit_code != 0, r.output
    assert isinstance(r.exception, SystemExit), repr(r.exception)  # not an uncaught error
    assert "Traceback" not in r.output
    err = r.stderr.strip().splitlines()
    assert err and expected in r.stderr, r.stderr
    # Click's usage errors add a usage line and a hint; the message itself is one line.
    assert sum(line.startswith("Error") for line in err) == 1, r.stderr


@pytest.mark.parametrize("name", ["", "  "])
def test_an_empty_corpus_name_is_refused_before_the_database_opens(corpus_db, tmp_path, name):
    # It crashed in the scan's plan (KeyError) once the database had been created.
    db = tmp_path / "new.duckdb"
    files = str(corpus_db["root"] / "data")
    r = CliRunner().invoke(main, ["ingest", files, "--db", str(db), "--corpus", name])
    assert r.exit_code == 2 and isinstance(r.exception, SystemExit), repr(r.exception)
    assert f"Invalid value for --corpus: 'corpus' must be a non-empty name (got {name!r})" in (
        r.stderr
    )
    assert not db.exists()


def test_the_labels_survived_every_bad_invocation(corpus_db):
    r = CliRunner().invoke(main, ["query", "--db", corpus_db["db"], "SELECT count(*) FROM labels"])
    assert r.exit_code == 0 and r.output.split("\n")[2].strip() == "3"


def test_a_query_file_of_another_skeleton_layout(corpus_db):
    r = CliRunner().invoke(
        main,
        [
            "similar",
            str(corpus_db["other"]),
            "--codebook",
            "cb",
            "--level",
            "4",
            "--db",
            corpus_db["db"],
        ],
    )
    assert r.exit_code == 1 and isinstance(r.exception, SystemExit), repr(r.exception)
    assert "codebook 'cb' was trained on other skeletons" in r.stderr, r.stderr


def test_a_symlink_loop_argument(corpus_db, tmp_path):
    r = CliRunner().invoke(
        main, ["ingest", str(corpus_db["loop"]), "--db", str(tmp_path / "x.duckdb")]
    )
    assert r.exit_code == 1 and isinstance(r.exception, SystemExit), repr(r.exception)
    assert "symbolic links" in r.output, r.output


@pytest.mark.parametrize(
    "args",
    [
        ["label", "--model", "m"],
        ["encode", "--codebook", "cb"],
        ["train", "--model", "m"],
        ["labels", "import", "{csv}"],
        ["codebook", "fit", "--codebook", "cb"],
    ],
)
def test_a_writing_command_on_a_missing_database_creates_nothing(tmp_path, args):
    # A mistyped --db made an empty database and its three folders, then failed.
    csv = tmp_path / "l.csv"
    csv.write_text("clip_id,class\n05_01,walk\n")
    db = tmp_path / "typo.duckdb"
    r = CliRunner().invoke(main, [*(a.format(csv=csv) for a in args), "--db", str(db)])
    assert r.exit_code == 1 and "no database at" in r.stderr, r.output
    assert list(tmp_path.iterdir()) == [csv]


def test_run_without_labels_and_without_the_model_fails_before_any_work(tmp_path):
    # It ingested every file (a 432-clip corpus: ~10 s) and only then said there was no
    # model to label them with; on a new --db it also left that database behind.
    write_clip(tmp_path / "data", "05_01", n_frames=4, seed=1)
    db = tmp_path / "db" / "m.duckdb"
    run = ["run", str(tmp_path / "data"), "--db", str(db), "--model", "m", "-q"]
    r = CliRunner().invoke(main, run)
    no_model = "Error: no model 'm' in the database: pass --labels FILE.csv to train it"
    assert (r.exit_code, r.stderr.strip()) == (1, no_model), r.output
    assert not (tmp_path / "db").exists()
    # An existing database without that model: refused before the new file is read.
    db.parent.mkdir()
    mocapdb.connect(db).close()
    r = CliRunner().invoke(main, run)
    assert (r.exit_code, r.stderr.strip()) == (1, no_model), r.output
    con = duckdb.connect(str(db), read_only=True)
    try:
        assert con.execute("SELECT count(*) FROM clips").fetchone() == (0,)
    finally:
        con.close()


@pytest.mark.parametrize(
    ("csv_text", "extra", "error"),
    [
        (
            "clip_id,class\n05_01,walk\n",
            ["--label-column", "nope"],
            "--label-column 'nope' is not a column",
        ),
        ("clip_id,class\n05_01,unknown\n", [], "clip '05_01' is labelled 'unknown'"),
        ("clip_id,class\n05_01,walk\n05_01,run\n", [], "clip '05_01' has more than one label"),
    ],
)
def test_run_with_labels_it_cannot_train_on_fails_before_any_work(tmp_path, csv_text, extra, error):
    # A wrong --label-column was found after the whole ingest; on a new --db it also left
    # that database behind.
    write_clip(tmp_path / "data", "05_01", n_frames=4, seed=1)
    csv = write(tmp_path / "l.csv", csv_text)
    db = tmp_path / "db" / "m.duckdb"
    run = ["run", str(tmp_path / "data"), "--db", str(db), "--model", "m", "--labels", str(csv)]
    r = CliRunner().invoke(main, [*run, *extra, "-q"])
    assert r.exit_code == 1 and error in r.stderr, r.output
    assert not (tmp_path / "db").exists()
    db.parent.mkdir()
    mocapdb.connect(db).close()
    r = CliRunner().invoke(main, [*run, *extra, "-q"])
    assert r.exit_code == 1 and error in r.stderr, r.output
    con = duckdb.connect(str(db), read_only=True)
    try:
        assert con.execute("SELECT count(*) FROM clips").fetchone() == (0,)
    finally:
        con.close()


def test_a_read_only_command_on_a_missing_database(tmp_path):
    r = CliRunner().invoke(main, ["query", "--db", str(tmp_path / "none.duckdb"), "SELECT 1"])
    assert r.exit_code == 1 and "no database at" in r.stderr
    assert not (tmp_path / "none.duckdb").exists()  # a reader creates nothing


@pytest.fixture(scope="module")
def job_db(tmp_path_factory):
    """A synthetic corpus after `mocapdb run --model m`: a model, its ranges model and the
    job's string codebook ``m:strings``, encoded, with neighbours."""
    root = tmp_path_factory.mktemp("cli_job")
    rows = []
    for i in range(1, 7):
        write_clip(root / "data", f"0{i % 3 + 1}_0{i}", n_frames=60, seed=i)
        rows.append(f"0{i % 3 + 1}_0{i},{'walk' if i % 2 else 'run'}\n")
    csv = write(root / "labels.csv", "clip_id,class\n" + "".join(rows))
    db = str(root / "m.duckdb")
    run = ["run", str(root / "data"), "--db", db, "--model", "m", "--executor", "serial", "-q"]
    r = CliRunner().invoke(main, [*run, "--labels", str(csv)])
    assert r.exit_code == 0, r.output
    return {"db": db, "run": run}


def _strings_and_neighbors(db):
    r = CliRunner().invoke(
        main,
        [
            "query",
            "--db",
            db,
            "SELECT (SELECT count(*) FROM motion_strings WHERE codebook_id = 'm:strings'),"
            " (SELECT count(*) FROM neighbors WHERE codebook_id = 'm:strings')",
        ],
    )
    assert r.exit_code == 0, r.output
    return r.output.split("\n")[2].split()


@pytest.mark.parametrize(
    ("codebook_id", "owner"),
    [("m:strings", "m"), ("m:pose0", "m"), ("m:ranges:pose0", "m:ranges")],
)
def test_codebook_fit_refuses_a_models_codebook(job_db, codebook_id, owner):
    before = _strings_and_neighbors(job_db["db"])
    assert int(before[0]) > 0 and int(before[1]) > 0
    fit = ["codebook", "fit", "--db", job_db["db"], "--levels", "2", "-q", "--codebook"]
    r = CliRunner().invoke(main, [*fit, codebook_id])
    assert r.exit_code == 1 and isinstance(r.exception, SystemExit), repr(r.exception)
    assert f"codebook {codebook_id!r} belongs to model {owner!r}" in r.stderr, r.stderr
    assert _strings_and_neighbors(job_db["db"]) == before
    # The job still fits and reads its own string codebook; a user's own set refits freely.
    r = CliRunner().invoke(main, job_db["run"])
    assert r.exit_code == 0, r.output
    for _ in range(2):
        r = CliRunner().invoke(main, [*fit, "mine"])
        assert r.exit_code == 0, r.output


# A mocapdb command that sends itself SIGINT once its main thread is inside DuckDB (the
# evidence: Corpus.execute on top of that thread's stack), not after a guessed delay.
INTERRUPTED_IN_DUCKDB = """
import os, signal, sys, threading, time
from mocapdb.cli import main

def interrupt_once_in_duckdb():
    main_thread = threading.main_thread().ident
    while True:
        frame = sys._current_frames().get(main_thread)
        if frame and frame.f_code.co_name == "execute" and "corpus" in frame.f_code.co_filename:
            break
        time.sleep(0.01)
    time.sleep(0.3)
    os.kill(os.getpid(), signal.SIGINT)

threading.Thread(target=interrupt_once_in_duckdb, daemon=True).start()
main(sys.argv[1:])
"""


def test_ctrl_c_while_duckdb_runs_a_statement_is_aborted_not_a_traceback(tmp_path):
    """DuckDB takes a Ctrl-C that comes while it runs a statement and raises its own
    "Query interrupted", a RuntimeError: a user's long query, or an ingest's commit, ended
    in a traceback where any other moment gives click's "Aborted!"."""
    db = tmp_path / "m.duckdb"
    mocapdb.connect(db).close()
    seconds_of_work = "SELECT sum(i) FROM range(10000000000) t(i)"  # ~10 s if not stopped
    done = subprocess.run(
        [sys.executable, "-c", INTERRUPTED_IN_DUCKDB, "query", "--db", str(db), seconds_of_work],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=sigint_default,
    )
    assert (done.returncode, done.stderr.split()) == (1, ["Aborted!"]), done.stderr


# The installed `mocapdb` command, started as its console script starts it, sending itself
# SIGINT while its commands load (a frame of mocapdb/cli/ on the main thread's stack).
INTERRUPTED_WHILE_LOADING = """
import os, signal, sys, threading, time
from importlib.metadata import entry_points

(command,) = entry_points(group="console_scripts", name="mocapdb")

def interrupt_while_the_commands_load():
    main_thread = threading.main_thread().ident
    while True:
        frame = sys._current_frames().get(main_thread)
        while frame is not None:
            if os.sep + os.path.join("mocapdb", "cli", "") in frame.f_code.co_filename:
                os.kill(os.getpid(), signal.SIGINT)
                return
            frame = frame.f_back
        time.sleep(0.001)

threading.Thread(target=interrupt_while_the_commands_load, daemon=True).start()
sys.argv[0] = "mocapdb"
sys.exit(command.load()())
"""


def test_ctrl_c_while_the_commands_load_is_aborted_not_a_traceback(tmp_path):
    """Loading the commands takes ~0.3 s: a Ctrl-C then printed a KeyboardInterrupt
    traceback (7 of 15 runs interrupted at 0.02-0.58 s), since click handles it only once
    they are loaded."""
    db = tmp_path / "m.duckdb"
    mocapdb.connect(db).close()
    done = subprocess.run(
        [sys.executable, "-c", INTERRUPTED_WHILE_LOADING, "query", "--db", str(db), "SELECT 1"],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=sigint_default,
    )
    assert (done.returncode, done.stderr.split()) == (1, ["Aborted!"]), done.stderr


def test_import_mocapdb_loads_no_database_code():
    # What the console command imports before its guard: mocapdb's __init__ must stay light.
    code = "import sys, mocapdb; print(sorted(m for m in sys.modules if m in ('duckdb', 'pyarrow', 'numpy', 'mocapdb.corpus')))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stdout.strip() == "[]", done.stdout + done.stderr
    assert mocapdb.connect.__module__ == "mocapdb.corpus" and "connect" in dir(mocapdb)


def wrapped(error: Exception) -> Exception:
    """``error`` as a named statement raises it (sql/: a MocapdbError from DuckDB's)."""
    outer = MocapdbError(f"{error} (at sql/ingest.sql:16, statement 'replace_clips')")
    outer.__cause__ = error
    return outer


STREAM_INTERRUPTED = (
    "Invalid Input Error: exporting a stream from the object registered as 'staged_clips' "
    "failed: KeyboardInterrupt: "
)


@pytest.mark.parametrize(
    ("error", "seen_as"),
    [
        (RuntimeError("Query interrupted"), KeyboardInterrupt),
        (wrapped(duckdb.InterruptException("INTERRUPT Error: Interrupted!")), KeyboardInterrupt),
        (wrapped(duckdb.InvalidInputException(STREAM_INTERRUPTED)), KeyboardInterrupt),
        (
            wrapped(duckdb.CatalogException("Catalog Error: Table x does not exist")),
            click.ClickException,
        ),
        (duckdb.InvalidInputException("Invalid Input Error: bad value"), click.ClickException),
        (RuntimeError("something else"), RuntimeError),
    ],
    ids=["query interrupted", "interrupt", "stream", "catalog", "invalid input", "other"],
)
def test_duckdbs_reports_of_a_ctrl_c_are_a_keyboard_interrupt(error, seen_as):
    @library_errors
    def command():
        raise error

    with pytest.raises(seen_as):
        command()
