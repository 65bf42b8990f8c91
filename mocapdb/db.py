"""``connect()``: the one way in. Opens DuckDB, applies the schema, registers the UDFs."""

from __future__ import annotations

import atexit
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

import duckdb

from mocapdb import sqlfiles
from mocapdb.errors import DatabaseLockedError, MocapdbError

MEMORY = ":memory:"


def connect(path=MEMORY, *, read_only: bool = False) -> duckdb.DuckDBPyConnection:
    """Open (or create) a mocapdb database.

    Parameters
    ----------
    path : str or Path
        A DuckDB file, or ``":memory:"``. A file database keeps its frames as Parquet in the
        folder ``<stem>_frames`` beside it; an in-memory one in a temporary folder that lives
        as long as the process.
    read_only : bool
        Open without writing (several readers may share a file). The schema must exist.

    Raises
    ------
    DatabaseLockedError
        Another process has the file open for writing.
    """
    path = str(path)
    try:
        con = duckdb.connect(path, read_only=read_only)
    except duckdb.IOException as e:
        if "lock" in str(e).lower():
            raise DatabaseLockedError(
                f"database {path} is locked by another process (is an ingest or job running?): {e}"
            ) from e
        raise MocapdbError(f"cannot open database {path}: {e}") from e
    if not read_only:
        for file in sqlfiles.schema_files():
            con.execute(sqlfiles.schema_script(file))
        _ensure_frames_dir(con, path)
        refresh_frames_view(con)
    from mocapdb.udfs.register import register_all

    register_all(con)
    return con


def one_row(con: duckdb.DuckDBPyConnection, sql: str, params=()) -> dict | None:
    """The first row of a query as {column: value}, or None when it returns no row."""
    cur = con.execute(sql, params)
    rows = cur.fetchall()  # not fetchone(): an unfinished result blocks the connection
    return dict(zip([d[0] for d in cur.description], rows[0], strict=True)) if rows else None


def frames_dir(con: duckdb.DuckDBPyConnection) -> Path:
    """The folder that holds this database's frame Parquet files."""
    row = con.execute("SELECT value FROM meta WHERE key = 'frames_dir'").fetchall()
    row = row[0] if row else None
    if row is None:
        raise MocapdbError("database has no frames folder (was it created by mocapdb.connect?)")
    p = Path(row[0])
    if not p.is_absolute():
        p = _db_dir(con) / p
    return p


def refresh_frames_view(con: duckdb.DuckDBPyConnection) -> None:
    """(Re)create the ``frames`` and ``frame_values`` views over the Parquet files."""
    root = frames_dir(con)
    if any(root.glob("subject=*/*.parquet")):
        glob = sqlfiles.literal(str(root / "**" / "*.parquet"))
        sqlfiles.run(con, "frames_view.sql", "frames_view", frames_glob=glob)
    else:
        sqlfiles.run(con, "frames_view.sql", "frames_view_empty")
    sqlfiles.run(con, "frames_view.sql", "frame_values_view")


def _db_dir(con) -> Path:
    rows = con.execute(
        "SELECT path FROM duckdb_databases() WHERE database_name = current_database()"
    ).fetchall()
    row = rows[0] if rows else None
    return Path(row[0]).resolve().parent if row and row[0] else Path.cwd()


def _ensure_frames_dir(con, path: str) -> None:
    row = con.execute("SELECT value FROM meta WHERE key = 'frames_dir'").fetchall()
    row = row[0] if row else None
    if row is None:
        if path == MEMORY:
            folder = tempfile.mkdtemp(prefix="mocapdb-frames-")
            atexit.register(shutil.rmtree, folder, ignore_errors=True)
            value = folder
        else:
            # Relative to the database file, so that the pair can be moved together.
            value = Path(path).stem + "_frames"
        con.execute("INSERT INTO meta VALUES ('frames_dir', ?)", [value])
    frames_dir(con).mkdir(parents=True, exist_ok=True)


@contextmanager
def transaction(con: duckdb.DuckDBPyConnection):
    """One DuckDB transaction: committed if the block ends, rolled back if it raises."""
    con.execute("BEGIN TRANSACTION")
    try:
        yield con
    except BaseException:
        con.execute("ROLLBACK")
        raise
    con.execute("COMMIT")


@contextmanager
def staged(con: duckdb.DuckDBPyConnection, **tables):
    """Arrow tables visible to SQL under their keyword names for the duration of the block
    (the named statements read ``staged_*`` relations)."""
    for name, table in tables.items():
        con.register(name, table)
    try:
        yield con
    finally:
        for name in tables:
            con.unregister(name)
