"""``connect()`` and the :class:`Corpus` it returns: the one way into a mocapdb database.

A Corpus owns the DuckDB connection, the folders beside the database file (the frames'
Parquet files and the models' artefacts) and the named queries of :mod:`mocapdb.sql`. It
applies the schema and registers every UDF, so that each pipeline stage takes a Corpus and
nothing else.

The folders are found one way: their paths are recorded in the ``meta`` table relative to the
database's folder, so the database and its folders can be moved or copied together. The
``frames`` view stored in the file reads them by that relative path, which resolves in the
database's folder: every mocapdb connection sets DuckDB's ``file_search_path`` to it, and a
plain DuckDB client started there finds it too. An in-memory database keeps its folders in a
temporary directory that is removed when it is closed (or at exit), never in the working
directory.

A writer keeps the database's writer lock (:mod:`mocapdb.writer_lock`) while it is open, and
may close its connection between transactions (:meth:`Corpus.release`) so that readers in
other processes get in; the next statement reopens it.

Each database claims its folders with a marker file holding its id, so two databases can
never share (and sweep) one frames folder: opening a database whose recorded folder belongs
to another database is refused.
"""

from __future__ import annotations

import atexit
import os
import re
import shutil
import tempfile
import time
import uuid
from contextlib import contextmanager
from pathlib import Path

import duckdb

from mocapdb import sql, stored
from mocapdb.errors import DatabaseLockedError, MocapdbError
from mocapdb.udfs.register import register_all
from mocapdb.writer_lock import ReaderWaiting, WriterLock, let_readers_in

MEMORY = ":memory:"
_OWNER_FILE = ".mocapdb-owner"
_SAFE = re.compile(r"[^A-Za-z0-9._-]")
# Folders of a new database: beside the file, named after the whole file name, so that
# ``mocap.duckdb`` and ``mocap.db`` in one folder never share one.
_FOLDERS = {"frames_dir": "frames", "models_dir": "models"}
# How long a released writer waits for readers to let go of the file when it reopens it:
# readers hold it for one query or request (milliseconds to seconds).
REOPEN_WAIT_S = 60.0


class Corpus:
    """An open mocapdb database. Use :func:`connect` to get one.

    Attributes
    ----------
    con : duckdb.DuckDBPyConnection
        The connection, with every mocapdb UDF registered.
    path : Path or None
        The database file (None in memory).
    read_only : bool
    q : mocapdb.sql.Bound
        The named statements: ``corpus.q.job.model_exists(model="hdm05")``.
    """

    def __init__(self, con: duckdb.DuckDBPyConnection, path: Path | None, read_only: bool):
        self._con: duckdb.DuckDBPyConnection | None = con
        self.path = path
        self.read_only = read_only
        self._tmp: str | None = None
        self._folders: dict[str, Path] = {}
        self._busy = 0  # open transactions and staged blocks: no release inside them
        self._writer_lock: WriterLock | None = None
        self._closed = False
        self._moved = False  # copied or renamed with its folders since the last write

    # -- the connection -------------------------------------------------------------------

    @property
    def con(self) -> duckdb.DuckDBPyConnection:
        """The DuckDB connection, reopened if :meth:`release` closed it."""
        if self._con is None:
            if self._closed:
                raise MocapdbError(f"database {self.path or MEMORY} was closed")
            self._con = _reopen(self)
        return self._con

    @property
    def q(self) -> sql.Bound:
        # Bound to the live connection, not to today's: a ``corpus.q.job`` kept in a local
        # variable still works after a release and reopen.
        return sql.bind(_LiveConnection(self))

    def release(self) -> None:
        """Close the DuckDB connection until it is next used.

        DuckDB lets no other process open a file that one process has open for writing, not
        even to read it. A long job calls this between its short transactions, so that
        readers (`mocapdb query`, the viewer, a notebook) get in; the next statement reopens
        the file (waiting up to ``REOPEN_WAIT_S`` for those readers to finish). The job's
        claim on the database, its writer lock, is kept: a second writer still fails at
        once. Nothing to do in memory, or inside a transaction or a staged block.
        """
        if self.path is None or self._busy or self._con is None:
            return
        con, self._con = self._con, None
        con.close()

    # -- what a user's SQL needs ----------------------------------------------------------

    def execute(self, statement: str, params=None):
        """Run a user's own SQL (tests, `mocapdb query`); returns the DuckDB cursor."""
        return (
            self.con.execute(statement, params)
            if params is not None
            else self.con.execute(statement)
        )

    def executemany(self, statement: str, params):
        return self.con.executemany(statement, params)

    def register(self, name: str, table):
        return self.con.register(name, table)

    # -- the folders beside the database --------------------------------------------------

    @property
    def frames_dir(self) -> Path:
        """The folder of this database's frame Parquet files."""
        return self._folders["frames_dir"]

    @property
    def models_dir(self) -> Path:
        """The folder of this database's model artefacts."""
        return self._folders["models_dir"]

    @property
    def db_dir(self) -> Path:
        return self.path.parent if self.path is not None else Path(self._tmp)

    # -- transactions ---------------------------------------------------------------------

    @contextmanager
    def transaction(self):
        """One DuckDB transaction: committed if the block ends, rolled back if it raises."""
        self._writable()
        con = self.con
        con.begin()
        self._busy += 1
        try:
            yield self
        except BaseException:
            con.rollback()
            raise
        else:
            con.commit()
        finally:
            self._busy -= 1

    @contextmanager
    def staged(self, **tables):
        """Arrow tables visible to SQL under their keyword names for the duration of the
        block (the named statements read ``staged_*`` relations)."""
        con = self.con
        for name, table in tables.items():
            con.register(name, table)
        self._busy += 1
        try:
            yield self
        finally:
            self._busy -= 1
            for name in tables:
                con.unregister(name)

    def refresh_frames_view(self) -> None:
        """(Re)create the ``frames`` view over the Parquet files (a reader need not: the
        stored view's relative glob resolves through file_search_path; but a reader of a
        database copied or renamed since its last write makes its own temporary one)."""
        if self.read_only and not self._moved:
            return
        scope = "TEMP" if self.read_only else ""
        root = self.frames_dir
        if any(root.glob("*/*.parquet")):
            rel = Path(os.path.relpath(root, self.db_dir)).as_posix()
            glob = sql.literal(f"{rel}/*/*.parquet")
            self.q.frames_view.frames_view.format(frames_glob=glob, scope=scope)()
        else:
            self.q.frames_view.frames_view_empty.format(scope=scope)()
        self.q.frames_view.frame_values_view.format(scope=scope)()

    def check_output(self, out) -> Path:
        """``out`` as a Path, unless writing it would destroy this database (the file, its
        write-ahead log or lock, or anything in its folders: a user's ``--out``) or cannot
        work (a parent that is a file: checked now, not after minutes of work)."""
        out = Path(out)
        target = out.resolve()
        if self.path is not None:
            files = {Path(f"{self.path}{suffix}").resolve() for suffix in ("", ".wal", ".lock")}
            folders = [self.frames_dir.resolve(), self.models_dir.resolve()]
            if target in files or any(f == target or f in target.parents for f in folders):
                raise MocapdbError(
                    f"{out} is the database {self.path} or one of its files or folders: "
                    "write elsewhere"
                )
        parent = next((p for p in target.parents if p.exists()), None)
        if parent is not None and not parent.is_dir():
            raise MocapdbError(f"cannot write {out}: {parent} is not a folder")
        return out

    def _writable(self):
        if self.read_only:
            raise MocapdbError(f"database {self.path} is open read-only")

    # -- life cycle -----------------------------------------------------------------------

    def close(self) -> None:
        self._closed = True
        try:
            if self._con is not None:
                self._con.close()
                self._con = None
        finally:
            if self._writer_lock is not None:
                self._writer_lock.release()
                self._writer_lock = None
            if self._tmp is not None:
                shutil.rmtree(self._tmp, ignore_errors=True)
                self._tmp = None

    def __enter__(self) -> Corpus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        mode = "read-only" if self.read_only else "read-write"
        return f"<mocapdb.Corpus {self.path or MEMORY} ({mode})>"


class _LiveConnection:
    """Stands for a Corpus's current connection, whichever one that is."""

    __slots__ = ("_corpus",)

    def __init__(self, corpus: Corpus):
        self._corpus = corpus

    def __getattr__(self, name: str):
        return getattr(self._corpus.con, name)


def connect(path=MEMORY, *, read_only: bool = False, wait_s: float = 0.0) -> Corpus:
    """Open (or create) a mocapdb database.

    Parameters
    ----------
    path : str or Path
        A DuckDB file, or ``":memory:"``. A file database keeps its frames and models in
        folders beside it (recorded in its ``meta`` table); an in-memory one in a temporary
        folder removed when it is closed.
    read_only : bool
        Open without writing (several readers may share a file). The database must exist.
    wait_s : float
        While another process has the file open (DuckDB's lock: a writer locks out readers,
        a reader a writer), retry for up to this long (with a growing pause) before giving
        up with DatabaseLockedError.

    A read-write open of a file also takes the database's writer lock
    (:mod:`mocapdb.writer_lock`) until the Corpus is closed, at once or not at all: a second
    writer never queues, even while the first has released the file to its readers.

    Raises
    ------
    DatabaseLockedError
        Another process is writing the database (holds its writer lock), or has the file
        open for longer than ``wait_s``.
    MocapdbError
        The file is not a database, a read-only open of a missing file, or folders that
        another database claims.
    """
    memory = str(path) == MEMORY
    file = None if memory else Path(path).expanduser().absolute()
    if file is not None and read_only and not file.exists():
        raise MocapdbError(f"no database at {path} (run `mocapdb ingest` first)")
    if file is not None and "?" in str(file):
        # DuckDB reads what follows a '?' as URL parameters and writes its WAL elsewhere.
        raise MocapdbError(f"{path}: DuckDB cannot open a database whose path holds '?'")
    if file is not None and file.is_dir():
        raise MocapdbError(f"{path} is a folder, expected a DuckDB database file")
    if file is not None and not read_only:
        try:
            file.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise MocapdbError(f"cannot create the folder of {path}: {e.strerror or e}") from e
    # The writer lock first: a second writer is refused at once, whatever DuckDB's lock says
    # (the first may have released the file for its readers); then DuckDB's own lock, which
    # a reader may hold for a moment.
    writer_lock = WriterLock(file).acquire() if file is not None and not read_only else None
    try:
        if read_only and file is not None:
            con = _open_reader(file, path, wait_s)
        else:
            con = _open_waiting(MEMORY if memory else str(file), path, read_only, wait_s)
    except BaseException:
        if writer_lock is not None:
            writer_lock.release()
        raise
    corpus = Corpus(con, file, read_only)
    corpus._writer_lock = writer_lock
    try:
        if memory:
            corpus._tmp = tempfile.mkdtemp(prefix="mocapdb-")
            atexit.register(shutil.rmtree, corpus._tmp, ignore_errors=True)
        if not read_only:
            for script in sql.schema_files():
                con.execute(sql.schema_script(script))
        elif corpus.q.database.meta_value(key="frames_dir") is None:
            raise MocapdbError(f"{path} is not a mocapdb database (no frames folder recorded)")
        elif missing := corpus.q.database.missing_columns():
            raise MocapdbError(
                f"{path} was written by an older mocapdb (no {', '.join(missing)}): open it "
                "once for writing (e.g. `mocapdb ingest` or `mocapdb run`) to upgrade it"
            )
        _find_folders(corpus)
        _configure(con, corpus.db_dir)
        corpus.refresh_frames_view()
    except BaseException:
        corpus.close()
        raise
    return corpus


def _configure(con: duckdb.DuckDBPyConnection, db_dir: Path) -> None:
    """What every connection of a Corpus needs beyond the file itself."""
    # Relative paths (the stored frames view's glob) resolve in the database's folder
    # first; the working directory is still searched after it.
    sql.bind(con).database.set_file_search_path.format(folder=sql.literal(str(db_dir)))()
    register_all(con, loaders=_loaders())


def _reopen(corpus: Corpus) -> duckdb.DuckDBPyConnection:
    """A released Corpus's connection, opened again as :func:`connect` left it."""
    if not corpus.read_only:
        let_readers_in(corpus.path, REOPEN_WAIT_S)
    con = _open_waiting(str(corpus.path), corpus.path, corpus.read_only, REOPEN_WAIT_S)
    try:
        _configure(con, corpus.db_dir)
    except BaseException:
        con.close()
        raise
    return con


def _open_reader(file: Path, path, wait_s: float) -> duckdb.DuckDBPyConnection:
    """A read-only connection; a reader that has to wait says so (ReaderWaiting), so that a
    job between two commits lets it in first instead of reopening the file at once."""
    try:
        return _open_waiting(str(file), path, True, 0.0)
    except DatabaseLockedError:
        if wait_s <= 0:
            raise
    with ReaderWaiting(file):
        return _open_waiting(str(file), path, True, wait_s)


def _open_waiting(target: str, path, read_only: bool, wait_s: float):
    deadline = time.monotonic() + max(0.0, wait_s)
    pause = 0.05
    while True:
        try:
            return _open(target, read_only)
        except duckdb.IOException as e:
            if "lock" not in str(e).lower():
                raise MocapdbError(f"cannot open database {path}: {e}") from e
            if time.monotonic() + pause > deadline:
                waited = f" (waited {wait_s:g} s)" if wait_s > 0 else ""
                raise DatabaseLockedError(
                    f"database {path} is locked by another process (is an ingest or job "
                    f"running?){waited}: {e}"
                ) from e
        except duckdb.Error as e:
            raise MocapdbError(f"cannot open database {path}: {e}") from e
        time.sleep(pause)
        pause = min(pause * 2, 0.25)  # a reader gets in soon after a writer lets it


def _open(target: str, read_only: bool) -> duckdb.DuckDBPyConnection:
    try:
        return duckdb.connect(target, read_only=read_only)
    except duckdb.ConnectionException as e:
        # This process already has the file open for writing (a notebook, a test): DuckDB
        # lets it share that instance, not open a read-only one beside it. The Corpus still
        # promises not to write.
        if read_only and "different configuration" in str(e):
            return duckdb.connect(target)
        raise


def _find_folders(corpus: Corpus) -> None:
    """Read (or, for a new database, choose and record) the folders beside the database."""
    if corpus.q.database.meta_value(key="database_id") is None and not corpus.read_only:
        corpus.q.database.set_meta(key="database_id", value=uuid.uuid4().hex)
    db_id = corpus.q.database.meta_value(key="database_id")
    recorded = {key: corpus.q.database.meta_value(key=key) for key in _FOLDERS}
    moved = corpus._moved = corpus.path is not None and _copied_or_renamed(corpus, recorded, db_id)
    if moved and not corpus.read_only:
        # A copy must not keep its original's id: the two would accept each other's folders.
        db_id = uuid.uuid4().hex
        corpus.q.database.set_meta(key="database_id", value=db_id)
    for key, leaf in _FOLDERS.items():
        value = recorded[key]
        if corpus.path is None:
            value = str(Path(corpus._tmp) / leaf)
        elif value is None or moved:
            value = _legacy_or_new(corpus, key, leaf) if value is None else _own_name(corpus, leaf)
            if not corpus.read_only:
                corpus.q.database.set_meta(key=key, value=value)
        folder = Path(value)
        if not folder.is_absolute():
            folder = corpus.db_dir / folder
        if not corpus.read_only:
            folder.mkdir(parents=True, exist_ok=True)
            if moved:
                (folder / _OWNER_FILE).write_text(db_id + "\n", encoding="utf-8")
            elif db_id is not None:
                _claim(folder, db_id, corpus.path)
        corpus._folders[key] = folder


def _own_name(corpus: Corpus, leaf: str) -> str:
    # The folder name goes into a glob: only characters that mean nothing to one.
    return f"{_SAFE.sub('_', corpus.path.name)}.{leaf}"


def _copied_or_renamed(corpus: Corpus, recorded: dict, db_id) -> bool:
    """Whether this file is a copy or a renamed file of the database that recorded its
    folders under another file name, its own folders copied or renamed with it: then it
    uses those (a copy writing into its original's folders would sweep the original's
    files). A file copied without its folders, beside its original, is refused for writing;
    a file renamed alone keeps the folders it recorded."""
    names = {key: _own_name(corpus, leaf) for key, leaf in _FOLDERS.items()}
    other = {
        key: value
        for key, value in recorded.items()
        # a default name: beside the file, named after it (legacy names are not)
        if value is not None
        and Path(value).name == value
        and value != names[key]
        and value.endswith("." + _FOLDERS[key])
    }
    if not other:
        return False
    own = [corpus.db_dir / names[key] for key in other]
    if all(folder.is_dir() for folder in own):
        for folder in own:
            if _owner_of(folder) not in (None, db_id):
                raise MocapdbError(
                    f"{corpus.path} was copied or renamed, but the folder {folder} beside it "
                    "belongs to another mocapdb database: move that folder away first"
                )
        return True
    originals = [
        entry.name
        for entry in os.scandir(corpus.db_dir)
        if entry.name != corpus.path.name
        and f"{_SAFE.sub('_', entry.name)}.frames" == recorded["frames_dir"]
        and entry.is_file()
    ]
    if originals and not corpus.read_only:
        raise MocapdbError(
            f"{corpus.path} is a copy of {corpus.db_dir / originals[0]} made without its "
            f"folders: it would write into that database's {other.get('frames_dir') or other}. "
            "Copy the folders with it (cp -a the .frames and .models folders to "
            f"{names['frames_dir']} and {names['models_dir']})"
        )
    return False


def _owner_of(folder: Path) -> str | None:
    try:
        return (folder / _OWNER_FILE).read_text(encoding="utf-8").strip()
    except FileNotFoundError:
        return None
    except OSError as e:
        raise MocapdbError(f"cannot read {folder / _OWNER_FILE}: {e.strerror or e}") from e


def _legacy_or_new(corpus: Corpus, key: str, leaf: str) -> str:
    # Databases made before the folders were recorded kept models in <stem>_models.
    legacy = corpus.path.stem + "_" + leaf
    if key == "models_dir" and (corpus.db_dir / legacy).is_dir():
        return legacy
    return _own_name(corpus, leaf)


def _claim(folder: Path, db_id: str, db_path: Path | None) -> None:
    owner = _owner_of(folder)
    if owner is None:
        (folder / _OWNER_FILE).write_text(db_id + "\n", encoding="utf-8")
    elif owner != db_id:
        raise MocapdbError(
            f"folder {folder} belongs to another mocapdb database (its {_OWNER_FILE} says "
            f"{owner[:12]}..., {db_path} is {db_id[:12]}...): refusing to share it"
        )


def _loaders() -> dict:
    # What the UDFs read from tables, injected so that udfs/ imports no glue.
    return {"tree": stored.TREES, "subclip_index": stored.SUBCLIP_INDEXES}
