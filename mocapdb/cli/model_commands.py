"""Commands over models: ``train``, ``label``, ``evaluate``."""

from __future__ import annotations

from pathlib import Path

import click

from mocapdb.cli.app import (
    clip_options,
    db_option,
    executor_options,
    library_errors,
    main,
    open_corpus,
)
from mocapdb.models.protocols import PROTOCOLS
from mocapdb.models.registry import DEFAULT_METHOD, user_methods
from mocapdb.pipeline.evaluate import evaluate as run_evaluation
from mocapdb.pipeline.evaluate import format_report
from mocapdb.pipeline.executors import Executor
from mocapdb.pipeline.frames import select_clips
from mocapdb.pipeline.label import label_clips
from mocapdb.pipeline.train import train_model


@main.command()
@db_option
@click.option("--model", required=True, help="Name to store the model under.")
@click.option(
    "--method",
    type=click.Choice(user_methods()),
    default=DEFAULT_METHOD,
    show_default=True,
    help="improved (this project's model) or one of the paper's Methods A-D.",
)
@click.option("--labels-source", help="Train on this label source only (default: all labels).")
@click.option("--random-state", default=0, show_default=True, type=int)
@click.option(
    "--representation",
    help="Features to train on instead of the method's default, e.g. portable (any rig).",
)
@library_errors
def train(db_path, model, method, labels_source, random_state, representation):
    """Train a classifier on the labelled clips and store it in the database.

    Its trees are stored as codebook sets MODEL:pose0, MODEL:velocity0, ... (MODEL:strings
    for Methods A-D). Re-training MODEL replaces them; a codebook of those names that is
    not the model's (one of your own) is refused before any fitting.

    \b
    Example:
        mocapdb train --db mocap.duckdb --labels-source hdm05 --model hdm05
        mocapdb train --db mocap.duckdb --labels-source hdm05 --method D --model paper-d
        mocapdb train --db mocap.duckdb --labels-source hdm05 --model any-rig \\
            --representation portable
    """
    with open_corpus(db_path) as db:
        r = train_model(
            db,
            model,
            method=method,
            labels_source=labels_source,
            random_state=random_state,
            representation=representation,
        )
    click.echo(
        f"model {r.model} ({r.method}): {r.n_clips} clips, {len(r.classes)} classes, "
        f"fitted in {r.fit_seconds:.1f} s; codebooks {', '.join(r.codebook_ids)}"
    )


@main.command()
@db_option
@click.option("--model", required=True, help="A model stored by `mocapdb train`.")
@clip_options
@executor_options
@library_errors
def label(db_path, model, selection, executor):
    """Label clips with a stored model: writes the scores and predictions tables.

    A prediction's label is the model's decision: one of its classes, or 'unknown' for a
    clip unlike all of them; best_label is the class it would name anyway, confidence the
    calibrated probability that best_label is right, novelty what the decision compared
    with the model's novelty_threshold.

    \b
    Example:
        mocapdb label --db mocap.duckdb --model hdm05
        mocapdb query --db mocap.duckdb "SELECT clip_id, label, best_label, confidence
            FROM predictions WHERE model = 'hdm05' AND label = 'unknown'"
    """
    with open_corpus(db_path) as db, Executor(executor) as workers:
        r = label_clips(db, model, select_clips(db, selection), executor=workers)
    shown = ", ".join(f"{k} {v}" for k, v in r.counts.items())
    click.echo(f"model {r.model}: labelled {r.n_clips} clips ({shown})")
    if r.skipped:
        click.echo(f"skipped: {r.skipped_note}")


@main.command()
@db_option
@click.option("--protocol", type=click.Choice(PROTOCOLS), required=True)
@click.option("--labels-source", help="Evaluate on this label source (default: all labels).")
@click.option(
    "--test-subjects",
    default="mm,tr",
    show_default=True,
    help="Test subjects of --protocol xsub and openset.",
)
@click.option("--seeds", default="0", show_default=True, help="Comma-separated random seeds.")
@click.option(
    "--out", type=click.Path(file_okay=False), help="Folder for report.json and confusion.png."
)
@click.option(
    "--no-paper", is_flag=True, help="Only the default model, not Methods A-D (openset: always)."
)
@click.option("--quiet", "-q", is_flag=True, help="No progress lines.")
@library_errors
def evaluate(db_path, protocol, labels_source, test_subjects, seeds, out, no_paper, quiet):
    """Evaluate every method and setting on the folds of a protocol.

    cv5: the paper's stratified 5-fold CV; xsub: train on the other subjects, test on
    --test-subjects; loso: leave one subject out; openset: for each class in turn, train
    the default model on the other subjects' clips of the other classes and test on every
    clip of --test-subjects (AUROC of known against unknown, known clips labelled right and
    unknown clips rejected at the stored threshold). Every fit sees training clips only.
    --out writes report.json, confusion.png and reliability.png (calibration of the
    default model's confidence; its ECE is in report.json).

    \b
    Example:
        mocapdb evaluate --db mocap.duckdb --protocol xsub --labels-source hdm05 --out eval/
        mocapdb evaluate --db mocap.duckdb --protocol openset --labels-source hdm05
    """
    try:
        seed_list = tuple(int(s) for s in seeds.split(","))
    except ValueError:
        raise click.BadParameter(
            f"expected comma-separated integers (got {seeds!r})", param_hint="--seeds"
        ) from None
    # Checked before minutes of folds: a bad seed failed after the good ones had run, and a
    # repeated one reported a spread of 0 over copies of one run.
    if any(not 0 <= s < 2**32 for s in seed_list) or len(set(seed_list)) < len(seed_list):
        raise click.BadParameter(
            f"expected distinct integers in [0, 2**32) (got {seeds!r})", param_hint="--seeds"
        )
    with open_corpus(db_path, read_only=True) as db:
        report = run_evaluation(
            db,
            protocol,
            source=labels_source,
            test_subjects=tuple(s.strip() for s in test_subjects.split(",")),
            seeds=seed_list,
            out=out,
            paper=not no_paper,
            progress=None if quiet else (lambda m: click.echo(m, err=True)),
        )
    click.echo(format_report(report))
    if out:
        written = ", ".join(str(Path(out) / f) for f in ("report.json", "confusion.png"))
        click.echo(f"wrote {written} and {Path(out) / 'reliability.png'}")
