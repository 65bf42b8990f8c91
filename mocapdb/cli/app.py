"""The ``mocapdb`` command group and what its commands share: the ``--db`` option, opening
the Corpus, the one error map (library errors become one line on stderr, exit 1, here and
only here), progress bars, level lists and tables.

Commands live in one module per group (``corpus_commands``, ``codebook_commands``,
``model_commands``, ``search_commands``, ``plot_commands``, ``job_command``); each is ten
lines around one pipeline call.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import sys
from pathlib import Path

# libdivsufsort's OpenMP threads spin-wait when the other core is busy, which makes each
# suffix sort 10-30x slower on a 2-core machine; one thread is what our batches want. It must
# be set before pydivsufsort loads, so here, at the program's edge.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import click
import duckdb

from mocapdb.corpus import Corpus, connect
from mocapdb.errors import MocapdbError
from mocapdb.pipeline.executors import KINDS, ExecutorSpec
from mocapdb.pipeline.frames import ClipSelection

DEFAULT_DB = "mocap.duckdb"
READER_WAIT_S = 10.0


def db_option(fn):
    return click.option(
        "--db",
        "db_path",
        default=DEFAULT_DB,
        show_default=True,
        type=click.Path(dir_okay=False),
        help="DuckDB database file (ingest and run create it if missing).",
    )(fn)


# What a command may raise for bad input or a bad environment, each shown as one line:
# the library's own errors, a bad argument value deep in a kernel, a DuckDB error from a
# user's SQL, an operating-system error (a full disk, a symlink loop, no permission).
CLEAN_ERRORS = (MocapdbError, ValueError, duckdb.Error, OSError)


def library_errors(fn):
    """Turn the library's exceptions into a one-line CLI error with exit status 1."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except click.ClickException:
            raise
        except Exception as e:
            if _interrupted_statement(e):  # Ctrl-C: click says "Aborted!", exit 1
                raise KeyboardInterrupt from e
            if isinstance(e, CLEAN_ERRORS):
                raise click.ClickException(_one_line(e)) from e
            if isinstance(e, RecursionError):
                raise click.ClickException(f"input nested too deeply: {e}") from e
            raise

    return wrapper


def _interrupted_statement(e: BaseException | None) -> bool:
    """Whether ``e`` (or what it wraps: a named statement's MocapdbError) is how DuckDB
    reports a Ctrl-C that came while it ran a statement. It takes the KeyboardInterrupt
    and raises "Query interrupted" (a RuntimeError, which printed a traceback) or its
    InterruptException; when the signal came while it pulled rows from Python (an Arrow
    stream being committed), an error that quotes the KeyboardInterrupt (the text is all
    that DuckDB keeps of an exception)."""
    while e is not None:
        if isinstance(e, duckdb.InterruptException):
            return True
        if isinstance(e, duckdb.InvalidInputException) and "KeyboardInterrupt" in str(e):
            return True
        if isinstance(e, RuntimeError) and str(e) == "Query interrupted":
            return True
        e = e.__cause__
    return False


def _one_line(e: BaseException) -> str:
    if isinstance(e, OSError) and e.strerror:
        where = f"{e.filename}: " if e.filename else ""
        return f"{where}{e.strerror}"
    return str(e) or type(e).__name__


@contextlib.contextmanager
def open_corpus(db_path: str, *, read_only: bool = False, create: bool = False):
    """The Corpus of ``--db``, closed at the end of the block. Only ``create`` commands
    (ingest, run) make a database: for the others a missing file is an error (a mistyped
    --db made an empty database and its folders, then failed)."""
    if not create and not Path(db_path).exists():
        raise MocapdbError(
            f"no database at {db_path} (`mocapdb ingest` or `mocapdb run` creates one)"
        )
    # Both wait a little for the file (a writer's short transaction, a reader's query); a
    # second writer still fails at once on the writer lock (a second cron run must not queue
    # behind the first).
    corpus: Corpus = connect(db_path, read_only=read_only, wait_s=READER_WAIT_S)
    try:
        yield corpus
    finally:
        corpus.close()


def parse_levels(text: str | None, option: str = "--levels") -> list[int] | None:
    """'1-8' or '4,6,12' -> list of ints (ascending ranges only)."""
    if not text:
        return None
    out = []
    for piece in text.split(","):
        a, _, b = piece.partition("-")
        try:
            lo, hi = int(a), int(b) if b else int(a)
        except ValueError:
            raise click.BadParameter(
                f"expected levels like '1-8' or '4,6' (got {text!r})", param_hint=option
            ) from None
        if lo > hi:
            raise click.BadParameter(
                f"range {piece!r} runs backwards; write it as {hi}-{lo}", param_hint=option
            )
        out += list(range(lo, hi + 1))
    return out


def parse_frame_range(text: str | None) -> tuple[int, int] | None:
    """'100-400' -> (100, 400), 1-based and inclusive."""
    if not text:
        return None
    a, _, b = text.partition("-")
    try:
        first, last = int(a), int(b)
    except ValueError:
        raise click.BadParameter(
            f"expected a range like 100-400 (got {text!r})", param_hint="--frames"
        ) from None
    if not 1 <= first <= last:
        raise click.BadParameter(
            f"expected first <= last, both >= 1 (got {text!r})", param_hint="--frames"
        )
    return first, last


def clip_options(fn):
    """--clips, --corpus, --subject, --label and --clips-query: which clips a command works
    on, passed to the command as one ``selection`` (a ClipSelection)."""
    options = [
        click.option("--clips", help="Comma-separated clip ids."),
        click.option("--corpus", "sel_corpus", help="Clips of this corpus."),
        click.option("--subject", help="Clips of this subject."),
        click.option("--label", help="Clips with this label (any label source)."),
        click.option(
            "--clips-query",
            help="A read-only SELECT over this database's tables returning clip_id.",
        ),
    ]

    @functools.wraps(fn)
    def wrapper(*args, clips, sel_corpus, subject, label, clips_query, **kwargs):
        ids = None if clips is None else tuple(c.strip() for c in clips.split(",") if c.strip())
        if ids == ():  # `--clips ""` (an empty variable in a script) is not "every clip"
            raise click.BadParameter(
                "expected at least one clip id (got none)", param_hint="--clips"
            )
        selection = ClipSelection(ids, sel_corpus, subject, label, clips_query)
        return fn(*args, selection=selection, **kwargs)

    for option in reversed(options):
        wrapper = option(wrapper)
    return wrapper


def executor_options(fn):
    """--executor, --workers, --scheduler: where per-clip work runs, passed to the command as
    one ``executor`` (an ExecutorSpec)."""

    @functools.wraps(fn)
    def wrapper(*args, executor_kind, workers, scheduler, **kwargs):
        kind = "dask" if scheduler and executor_kind == "processes" else executor_kind
        try:
            spec = ExecutorSpec(kind, workers, scheduler)
        except MocapdbError as e:  # e.g. --executor serial --scheduler ADDR
            raise click.UsageError(str(e)) from None
        return fn(*args, executor=spec, **kwargs)

    options = [
        click.option(
            "--executor",
            "executor_kind",
            type=click.Choice(KINDS),
            default="processes",
            show_default=True,
            help="serial, local worker processes, or a Dask cluster.",
        ),
        click.option(
            "--workers",
            type=click.IntRange(1),
            help="Worker processes (default: every core).",
        ),
        click.option(
            "--scheduler",
            help="A Dask scheduler's address, e.g. tcp://10.0.0.5:8786 (implies dask).",
        ),
    ]
    for option in reversed(options):
        wrapper = option(wrapper)
    return wrapper


def progress_bar(total: int, quiet: bool, unit: str):
    """A tqdm bar on stderr, or None when quiet or stderr is not a terminal."""
    if quiet or total < 2 or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, file=sys.stderr, dynamic_ncols=True)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="mocapdb")
def main():
    """mocapdb: a folder of ASF/AMC motion capture as a queryable DuckDB corpus.

    \b
    Example:
        mocapdb ingest ../shared/data --db mocap.duckdb
        mocapdb query --db mocap.duckdb "SELECT corpus, count(*) FROM clips GROUP BY 1"
    """


def json_option(fn):
    return click.option(
        "--json",
        "as_json",
        is_flag=True,
        help="Print one JSON array of row objects (the table's column names) instead.",
    )(fn)


def echo_rows(cols, rows, as_json: bool) -> None:
    """The result as a plain table, or as JSON for scripts."""
    if as_json:
        keys = unique_names(cols)
        out = [dict(zip(keys, (_jsonable(v) for v in r), strict=True)) for r in rows]
        click.echo(json.dumps(out, ensure_ascii=False))
    else:
        click.echo(format_table(cols, rows))


def unique_names(cols) -> list[str]:
    """Column names as JSON keys: a repeated name gets ``_1``, ``_2``, ... (a, a, a_1 -> a,
    a_1, a_1_1), as DuckDB names the columns of such a subquery, so no value is lost."""
    out: list[str] = []
    for c in cols:
        name, k = c, 1
        while name in out:
            name, k = f"{c}_{k}", k + 1
        out.append(name)
    return out


def _jsonable(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, int | float | str | bool) or v is None:
        return v
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    return str(v)


def format_table(cols, rows) -> str:
    """A plain text table, numbers right-aligned."""
    text = [[_cell(v) for v in r] for r in rows]
    widths = [max([len(c)] + [len(r[i]) for r in text]) for i, c in enumerate(cols)]
    numeric = [all(isinstance(r[i], int | float) for r in rows) and rows for i in range(len(cols))]

    def fmt(vals):
        return "  ".join(
            v.rjust(w) if num else v.ljust(w)
            for v, w, num in zip(vals, widths, numeric, strict=True)
        ).rstrip()

    lines = [fmt(cols), "  ".join("-" * w for w in widths)]
    lines += [fmt(r) for r in text]
    return "\n".join(lines)


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    text = str(v)
    return text if len(text) <= 60 else text[:57] + "..."
