from __future__ import annotations

import json

import click
import duckdb
import pytest
from click.testing import CliRunner
from factories import ingested_clips, write, write_clip

import mocapdb
from mocapdb.cli import main


def all_commands(group: click.Group, prefix=()):
    for name, cmd in group.commands.items():
        yield (*prefix, name), cmd
        if isinstance(cmd, click.Group):
            yield from all_commands(cmd, (*prefix, name))


COMMANDS = [" ".join(path) for path, _ in all_commands(main)]


def test_there_are_commands():
    assert {"ingest", "labels", "labels import", "query"} <= set(COMMANDS)


@pytest.mark.parametrize("command", ["", *COMMANDS])
def test_every_command_has_help_with_an_example(command):
    result = CliRunner().invoke(main, [*command.split(), "--help"])
    assert result.exit_code == 0, result.output
    assert "Example:" in result.output, f"`mocapdb {command} --help` shows no example"


def test_ingest_query_and_labels(tmp_path):
    data = tmp_path / "data"
    for i in (1, 2):
        write_clip(data, f"05_0{i}", n_frames=4, seed=i)
    db = str(tmp_path / "m.duckdb")
    runner = CliRunner()
    r = runner.invoke(main, ["ingest", str(data), "--db", db])
    assert r.exit_code == 0, r.output
    assert "ingested 2, replaced 0, unchanged 0, failed 0" in r.output
    r = runner.invoke(main, ["ingest", str(data), "--db", db])
    assert "ingested 0, replaced 0, unchanged 2, failed 0" in r.output
    r = runner.invoke(
        main, ["query", "--db", db, "SELECT clip_id, n_frames FROM clips ORDER BY clip_id"]
    )
    assert r.exit_code == 0
    assert r.output.split("\n")[2].split() == ["05_01", "4"]
    csv = write(tmp_path / "moves.csv", "clip_id,class\n05_01,walk\n77_01,run\n")
    r = runner.invoke(main, ["labels", "import", str(csv), "--db", db])
    assert r.exit_code == 0
    assert "source 'moves': 1 labels imported" in r.output
    assert "1 clip ids not in the corpus: 77_01" in r.output


def test_label_rows_without_a_clip_or_label_are_counted_not_dropped_silently(tmp_path):
    db = ingested_clips(tmp_path, n_frames=4)
    runner = CliRunner()
    csv = write(
        tmp_path / "moves.csv",
        "clip_id,class\n05_01,walk\n,run\n05_02,\n05_03,  \n",  # lines 3, 4 and 5 blank
    )
    r = runner.invoke(main, ["labels", "import", str(csv), "--db", db])
    assert r.exit_code == 0, r.output
    assert "source 'moves': 1 labels imported" in r.output
    assert "warning: 3 rows without a clip id or a label left out (line 3, 4, 5)" in r.output
    with duckdb.connect(db, read_only=True) as con:
        assert con.sql("SELECT clip_id, label FROM labels").fetchall() == [("05_01", "walk")]


def test_bad_file_exits_nonzero_with_location(tmp_path):
    data = tmp_path / "data"
    amc, _ = write_clip(data, "05_01", n_frames=3)
    write_clip(data, "05_02", n_frames=3)
    amc.write_text(
        amc.read_text().replace("ltibia", "ltibia 1 2", 1).replace("ltibia 1 2 ", "ltibia 1 2 ", 1)
    )
    r = CliRunner().invoke(main, ["ingest", str(data), "--db", str(tmp_path / "m.duckdb")])
    assert r.exit_code == 1
    assert f"error: {amc}:" in r.output and "bone 'ltibia' has" in r.output
    assert "ingested 1, replaced 0, unchanged 0, failed 1" in r.output


def test_library_errors_become_cli_errors(tmp_path):
    r = CliRunner().invoke(
        main, ["ingest", str(tmp_path / "nowhere"), "--db", str(tmp_path / "m.duckdb")]
    )
    assert r.exit_code == 1
    assert "no such file or folder" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(main, ["query", "--db", str(tmp_path / "m.duckdb"), "SELEC 1"])
    assert r.exit_code == 1 and "syntax error" in r.output.lower()


@pytest.fixture
def empty_db(tmp_path):
    db = tmp_path / "m.duckdb"
    mocapdb.connect(db).close()
    return str(db)


def test_query_json_prints_every_row_unless_asked_for_fewer(empty_db):
    sql = "SELECT range AS i FROM range(100)"
    r = CliRunner().invoke(main, ["query", "--db", empty_db, "--json", sql])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout) == [{"i": i} for i in range(100)] and r.stderr == ""
    r = CliRunner().invoke(main, ["query", "--db", empty_db, "--json", "--max-rows", "3", sql])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout) == [{"i": 0}, {"i": 1}, {"i": 2}]
    assert "more than 3 rows" in r.stderr
    r = CliRunner().invoke(main, ["query", "--db", empty_db, sql])  # the table stops at 40
    assert r.stdout.splitlines()[-1] == "... (more than 40 rows; use --max-rows)"
    assert len(r.stdout.splitlines()) == 2 + 40 + 1


def test_query_json_keeps_every_column_of_a_repeated_name(empty_db):
    sql = "SELECT 1 AS a, 2 AS a, 3 AS a_1, 4 AS a"
    r = CliRunner().invoke(main, ["query", "--db", empty_db, "--json", sql])
    assert r.exit_code == 0, r.output
    # The names DuckDB gives the columns of the same query as a subquery.
    assert duckdb.sql(f"SELECT * FROM ({sql})").columns == ["a", "a_1", "a_1_1", "a_2"]
    assert json.loads(r.stdout) == [{"a": 1, "a_1": 2, "a_1_1": 3, "a_2": 4}]
