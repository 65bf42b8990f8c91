"""``mocapdb run``: the scheduled ingest-and-label job, then example queries over its
result (``sql/examples.sql``)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from mocapdb import sql
from mocapdb.cli.app import (
    db_option,
    executor_options,
    format_table,
    library_errors,
    main,
    open_corpus,
)
from mocapdb.models.registry import DEFAULT_METHOD, user_methods
from mocapdb.pipeline.dask_client import check_reachable
from mocapdb.pipeline.job import JobSpec, check_training_labels, run_job
from mocapdb.pipeline.train import check_model_name


@main.command("run")
@click.argument("sources", nargs=-1, required=True, type=click.Path())
@db_option
@click.option("--model", required=True, help="Model to label with (trained here if missing).")
@click.option(
    "--labels",
    "labels_csv",
    type=click.Path(exists=True, dir_okay=False),
    help="Labels CSV to train the model from when it does not exist yet.",
)
@click.option("--label-column", default="class", show_default=True)
@click.option("--labels-source", help="Source name for those labels (default: CSV stem).")
@click.option(
    "--method",
    type=click.Choice(user_methods()),
    default=DEFAULT_METHOD,
    show_default=True,
)
@click.option(
    "--representation",
    help="Train the model on this representation, e.g. portable (clips of any rig).",
)
@click.option("--verify", is_flag=True, help="Hash every file, even unchanged-looking ones.")
@executor_options
@click.option("--quiet", "-q", is_flag=True, help="Only the summary.")
@library_errors
def run_command(
    sources,
    db_path,
    model,
    labels_csv,
    label_column,
    labels_source,
    method,
    representation,
    verify,
    executor,
    quiet,
):
    """The scheduled job: ingest new files, (train,) encode, label, refresh neighbours.

    Safe from cron: a second concurrent run exits at once (the database is locked), a
    re-run with nothing new does nothing, and a killed run is completed by the next one.

    \b
    Example:
        mocapdb run ../shared/data --db mocap.duckdb --model hdm05 \\
            --labels ../shared/data/hdm05/labels.csv --labels-source hdm05
    """
    check_reachable(executor)  # before the database is made, not after
    if not Path(db_path).exists():  # a new database has no model: checked before it is made
        check_training_labels(JobSpec(check_model_name(model), labels_csv, label_column))
    with open_corpus(db_path, create=True) as db:
        report = run_job(
            db,
            sources,
            model,
            labels_csv=labels_csv,
            label_column=label_column,
            labels_source=labels_source,
            method=method,
            verify=verify,
            representation=representation,
            executor=executor,
            progress=None if quiet else (lambda m: click.echo(m, err=True)),
        )
        click.echo(
            f"done in {report.seconds:.1f} s: "
            + "; ".join(s for s in report.steps if not s.startswith("failed"))
        )
        if not quiet:
            for st in sql.load("examples.sql").values():
                table = st.run(db.con, {"model": model})
                rows = [tuple(r.values()) for r in table.to_pylist()]
                click.echo(f"\n-- {st.doc}\n{st.sql}\n" + format_table(table.column_names, rows))
    if not report.ingest_ok:
        sys.exit(1)
