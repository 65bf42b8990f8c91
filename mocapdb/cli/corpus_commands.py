"""Commands over the corpus itself: ``ingest``, ``remove``, ``labels import``, ``query``,
``export``."""

from __future__ import annotations

import dataclasses
import sys

import click

from mocapdb.cli.app import (
    db_option,
    echo_rows,
    executor_options,
    json_option,
    library_errors,
    main,
    open_corpus,
    progress_bar,
)
from mocapdb.ingest.limits import DEFAULT_LIMITS
from mocapdb.ingest.scan import check_corpus, check_fps, find_amc_files
from mocapdb.pipeline.dask_client import check_reachable
from mocapdb.pipeline.executors import Executor
from mocapdb.pipeline.export import FORMATS, export_clip
from mocapdb.pipeline.ingest import ingest as run_ingest
from mocapdb.pipeline.label_sets import import_labels
from mocapdb.pipeline.remove import remove_clips


def _checked(check, hint: str):
    """A click callback running the library's check of an option's value: its ValueError
    becomes that option's usage error, before the database is opened."""

    def callback(_ctx, _param, value):
        if value is None:
            return None
        try:
            return check(value)
        except ValueError as e:
            raise click.BadParameter(str(e), param_hint=hint) from None

    return callback


@main.command()
@click.argument("paths", nargs=-1, required=True, type=click.Path())
@db_option
@click.option(
    "--corpus",
    callback=_checked(check_corpus, "--corpus"),
    help="Corpus name stored with each clip (default: the folder above amc/).",
)
@click.option(
    "--asf",
    type=click.Path(dir_okay=False),
    help="Skeleton for AMC files that the CMU/HDM05 naming rules cannot pair (a file they "
    "pair with another skeleton is refused).",
)
@click.option(
    "--fps",
    type=float,
    callback=_checked(check_fps, "--fps"),
    help="Frame rate of every clip (default: a clips CSV beside the files, else 120).",
)
@click.option(
    "--replace",
    is_flag=True,
    help="Let a file replace a clip of the same id that came from another path, and an ASF "
    "edited in place replace its subject's stored skeleton (if its DOFs are unchanged).",
)
@click.option(
    "--verify",
    is_flag=True,
    help="Hash every file, also those whose size, mtime and inode are unchanged.",
)
@click.option(
    "--max-mb",
    type=click.IntRange(1, 1 << 20),
    default=DEFAULT_LIMITS.max_bytes >> 20,
    show_default=True,
    help="Largest file, in MiB after decompression.",
)
@click.option(
    "--max-frames",
    type=click.IntRange(1),
    default=DEFAULT_LIMITS.max_frames,
    show_default=True,
    help="Most frames in one file.",
)
@executor_options
@click.option("--quiet", "-q", is_flag=True, help="No progress bar.")
@library_errors
def ingest(paths, db_path, corpus, asf, fps, replace, verify, max_mb, max_frames, executor, quiet):
    """Ingest AMC files (and their ASF skeletons) and BVH files into the database.

    Folders are walked for *.amc, *.amc.gz, *.bvh and *.bvh.gz. Each clip goes in whole
    or not at all; unchanged files are skipped, changed ones replace their clip, bad ones
    are reported (path:line: reason) and the rest still go in. Exits 1 if any file failed.

    \b
    Example:
        mocapdb ingest ../shared/data --db mocap.duckdb
        mocapdb ingest walk.amc --asf actor.asf --fps 60 --db mocap.duckdb
        mocapdb ingest ../shared/data --db mocap.duckdb --executor dask \\
            --scheduler tcp://10.0.0.5:8786
    """
    check_reachable(executor)  # before the database is made, not after
    with open_corpus(db_path, create=True) as db, Executor(executor) as workers:
        bar = progress_bar(len(find_amc_files(paths)), quiet, "clip")
        try:
            report = run_ingest(
                db,
                paths,
                asf=asf,
                fps=fps,
                corpus=corpus,
                replace=replace,
                verify=verify,
                limits=dataclasses.replace(
                    DEFAULT_LIMITS, max_bytes=max_mb << 20, max_frames=max_frames
                ),
                progress=(lambda _src: bar.update(1)) if bar else None,
                executor=workers,
            )
        finally:
            if bar:
                bar.close()
    for path, line, message in report.failed:
        where = f"{path}:{line}" if line else path
        click.echo(f"error: {where}: {message}", err=True)
    for note in report.notes:
        click.echo(f"note: {note}")
    click.echo(report.summary())
    if not report.ok:
        sys.exit(1)


@main.command()
@click.argument("clip_ids", nargs=-1)
@db_option
@click.option("--missing", is_flag=True, help="Also every clip whose source file is gone.")
@click.option(
    "--gone-folders",
    is_flag=True,
    help="With --missing: also the clips whose whole folder is missing or empty (refused "
    "without it: an unmounted disk looks like that).",
)
@click.option("--dry-run", is_flag=True, help="Say what would be removed; change nothing.")
@library_errors
def remove(clip_ids, db_path, missing, gone_folders, dry_run):
    """Take clips out of the database, with their labels, codes, predictions and segments.

    Ingest never drops a clip whose file has gone (an unmounted disk must not cost its
    labels): it says which ones, and this removes them. One transaction: a clip goes whole
    or stays whole. A clip whose file is still there comes back at the next ingest of its
    folder. --missing refuses, removing nothing, when a gone file's whole folder is missing
    or empty, unless --gone-folders says to remove those clips too.

    \b
    Example:
        mocapdb remove --missing --dry-run --db mocap.duckdb
        mocapdb remove 86_05 86_06 --db mocap.duckdb
    """
    if not clip_ids and not missing:
        raise click.UsageError("name the clips to remove, or pass --missing")
    if gone_folders and not missing:
        raise click.UsageError("--gone-folders goes with --missing")
    with open_corpus(db_path, read_only=dry_run) as db:
        report = remove_clips(
            db, clip_ids, missing=missing, gone_folders=gone_folders, dry_run=dry_run
        )
    for clip_id in report.removed:
        click.echo(f"{report.verb}: {clip_id}")
    if present := report.present_note():
        click.echo(f"note: {present}")
    for model, n in report.trained_on.items():
        click.echo(
            f"note: model {model!r} was trained on {n} of them: it keeps what it learnt "
            "(train it again to forget them)"
        )
    click.echo(report.summary())


@main.group()
def labels():
    """Class labels of clips.

    \b
    Example:
        mocapdb labels import ../shared/data/hdm05/labels.csv --db mocap.duckdb \\
            --clip-column clip_id --label-column class
    """


@labels.command("import")
@click.argument("csv_file", type=click.Path(exists=True, dir_okay=False))
@db_option
@click.option("--clip-column", default="clip_id", show_default=True)
@click.option("--label-column", default="class", show_default=True)
@click.option("--source", help="Name of this label set (default: the CSV's file stem).")
@library_errors
def labels_import(csv_file, db_path, clip_column, label_column, source):
    """Import labels from a CSV; re-importing a source replaces it.

    Rows whose clip is not in the corpus are reported and left out.

    \b
    Example:
        mocapdb labels import ../shared/data/hdm05/labels.csv --db mocap.duckdb \\
            --clip-column clip_id --label-column class --source hdm05
    """
    with open_corpus(db_path) as db:
        result = import_labels(
            db, csv_file, clip_column=clip_column, label_column=label_column, source=source
        )
    if result.unknown:
        shown = ", ".join(result.unknown[:10]) + (" ..." if len(result.unknown) > 10 else "")
        click.echo(f"warning: {len(result.unknown)} clip ids not in the corpus: {shown}", err=True)
    if result.blank:
        click.echo(f"warning: {result.blank_note()}", err=True)
    click.echo(f"source {result.source!r}: {result.imported} labels imported")


TABLE_ROWS = 40  # what `query` prints as a table unless --max-rows says otherwise


@main.command()
@click.argument("sql")
@db_option
@click.option(
    "--max-rows",
    type=click.IntRange(0),
    help="Rows to print (default: 40 in the table, every row with --json).",
)
@json_option
@library_errors
def query(sql, db_path, max_rows, as_json):
    """Run one SQL statement against the database (read-only) and print the result.

    The connection has every mocapdb UDF registered; more than one statement is refused.
    With --json a result cut by --max-rows says so on stderr, and a repeated column name
    gets a suffix (a, a -> a, a_1) as DuckDB names the columns of such a subquery.

    \b
    Example:
        mocapdb query --db mocap.duckdb "SELECT corpus, count(*) AS clips,
            sum(n_frames) AS frames FROM clips GROUP BY corpus ORDER BY corpus"
    """
    if not sql.strip():
        raise click.BadParameter("the SQL statement is empty", param_hint="SQL")
    with open_corpus(db_path, read_only=True) as db:
        # DuckDB would run every statement and return only the last one's result.
        statements = db.con.extract_statements(sql)
        if len(statements) != 1:
            kinds = ", ".join(st.type.name for st in statements)
            got = f"{len(statements)} ({kinds}); run them one at a time" if kinds else "none"
            raise click.BadParameter(f"expected one SQL statement, got {got}", param_hint="SQL")
        cur = db.execute(sql)
        if cur.description is None:
            return
        cols = [d[0] for d in cur.description]
        # A script reading --json expects the whole result unless it asked for fewer rows.
        if max_rows is None and as_json:
            rows, limit = cur.fetchall(), None
        else:
            limit = TABLE_ROWS if max_rows is None else max_rows
            rows = cur.fetchmany(limit + 1)
    echo_rows(cols, rows[:limit], as_json)
    if limit is not None and len(rows) > limit:
        # On stderr under --json, so that stdout stays one JSON document.
        click.echo(f"... (more than {limit} rows; use --max-rows)", err=as_json)


@main.command()
@click.argument("clip_id")
@db_option
@click.option("--format", "fmt", type=click.Choice(FORMATS), required=True)
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="File to write.")
@library_errors
def export(clip_id, db_path, fmt, out):
    """Write a stored clip as a BVH (from an AMC or a BVH clip) or an AMC file.

    AMC -> BVH keeps the ASF skeleton's joints: each BVH joint sits where its bone starts,
    so forward kinematics of the file gives the clip's joint positions back.

    \b
    Example:
        mocapdb export 02_01 --db mocap.duckdb --format bvh --out 02_01.bvh
        mocapdb similar 02_01.bvh --db mocap.duckdb --codebook portable
    """
    with open_corpus(db_path, read_only=True) as db:
        path = export_clip(db, clip_id, fmt, out)
    click.echo(f"wrote {path}")
