"""Commands over TSVQ codebooks: ``codebook fit``, ``codebook drop`` and ``encode``."""

from __future__ import annotations

import click

from mocapdb.cli.app import (
    clip_options,
    db_option,
    executor_options,
    library_errors,
    main,
    open_corpus,
    parse_levels,
    progress_bar,
)
from mocapdb.pipeline.codebooks import MAX_DEPTH, FitParams, drop_codebook, fit_codebooks
from mocapdb.pipeline.encode import encode_clips
from mocapdb.pipeline.executors import Executor
from mocapdb.pipeline.frames import select_clips
from mocapdb.pipeline.job import check_user_codebook


@main.group()
def codebook():
    """TSVQ codebooks fitted on the frames of the corpus.

    \b
    Example:
        mocapdb codebook fit --db mocap.duckdb --codebook cb1 --levels 13 \\
            --representation raw --clips-query "SELECT clip_id FROM clips WHERE corpus = 'hdm05'"
    """


@codebook.command("fit")
@db_option
@click.option("--codebook", "codebook_id", required=True, help="Name of the codebook set.")
@click.option(
    "--parts",
    default="full,torso,rhand,lhand,rleg,lleg",
    show_default=True,
    help="Comma-separated, each at most once: full (all columns) and/or the five body parts.",
)
@click.option(
    "--levels",
    "depth",
    default=13,
    show_default=True,
    type=click.IntRange(1, MAX_DEPTH),
    help="Depth of each tree (level n has 2^n codewords).",
)
@click.option(
    "--representation",
    default="raw",
    show_default=True,
    help="How frames become vectors, e.g. raw, wrapped, rotmat+heading+center, "
    "rotmat+heading+vel4.",
)
@clip_options
@click.option(
    "--subsample",
    default=1,
    show_default=True,
    type=click.IntRange(1),
    help="Fit on every k-th frame.",
)
@click.option(
    "--n-iter",
    default=20,
    show_default=True,
    type=click.IntRange(1),
    help="Lloyd iterations per level.",
)
@click.option("--random-state", default=0, show_default=True, type=int)
@click.option("--quiet", "-q", is_flag=True, help="No progress lines.")
@library_errors
def codebook_fit(
    db_path,
    codebook_id,
    parts,
    depth,
    representation,
    selection,
    subsample,
    n_iter,
    random_state,
    quiet,
):
    """Fit one TSVQ tree per part and store the set in codebook_sets / codebooks.

    Fitting again under the same name replaces the set and drops what was encoded with it.
    A model's sets are refused: its trees and, for a model NAME, NAME:strings (the string
    codebook `mocapdb run` fits and encodes with).

    \b
    Example:
        mocapdb codebook fit --db mocap.duckdb --codebook hdm05-raw --levels 13 \\
            --clips-query "SELECT clip_id FROM labels WHERE source = 'hdm05'"
    """
    with open_corpus(db_path) as db:
        check_user_codebook(db, codebook_id)
        params = FitParams(
            representation=representation,
            parts=tuple(p.strip() for p in parts.split(",") if p.strip()),
            depth=depth,
            n_iter=n_iter,
            subsample=subsample,
            random_state=random_state,
        )
        say = None if quiet else (lambda msg: click.echo(msg, err=True))
        clip_ids = None if selection.is_empty() else select_clips(db, selection)
        row = fit_codebooks(
            db, codebook_id, params, clips_query=selection.query, clip_ids=clip_ids, progress=say
        )
    click.echo(
        f"codebook {codebook_id}: {len(row['parts'])} trees to level {depth} on "
        f"{row['n_frames']:,} frames of {len(row['clips'])} clips "
        f"({row['representation']}) in {row['fit_seconds']:.1f} s"
    )


@codebook.command("drop")
@click.argument("codebook_id")
@db_option
@library_errors
def codebook_drop(codebook_id, db_path):
    """Drop a codebook set of your own and what was encoded with it (codes, strings,
    histograms, neighbours, sub-clip index). A model's sets are refused.

    \b
    Example:
        mocapdb codebook drop hdm05-raw --db mocap.duckdb
    """
    with open_corpus(db_path) as db:
        drop_codebook(db, codebook_id)
    click.echo(f"dropped codebook {codebook_id}")


@main.command()
@db_option
@click.option("--codebook", "codebook_id", required=True, help="Codebook set to encode with.")
@clip_options
@click.option("--string-levels", help="Levels of the motion strings, e.g. 1-13 (default: all).")
@click.option("--histogram-levels", help="Levels of the pose histograms (default: 1-8).")
@click.option("--new-only", is_flag=True, help="Skip clips already encoded with this codebook.")
@executor_options
@click.option("--quiet", "-q", is_flag=True, help="No progress bar.")
@library_errors
def encode(
    db_path, codebook_id, selection, string_levels, histogram_levels, new_only, executor, quiet
):
    """Encode clips with a codebook: frame_codes, motion_strings and pose_histograms.

    \b
    Example:
        mocapdb encode --db mocap.duckdb --codebook hdm05-raw
        mocapdb query --db mocap.duckdb "SELECT clip_id, len(symbols) FROM motion_strings
            WHERE codebook_id = 'hdm05-raw' AND level = 12 ORDER BY 2 DESC LIMIT 5"
    """
    strings = parse_levels(string_levels, "--string-levels")
    histograms = parse_levels(histogram_levels, "--histogram-levels")
    with open_corpus(db_path) as db, Executor(executor) as workers:
        clip_ids = select_clips(db, selection)
        bar = progress_bar(len(clip_ids), quiet, "clip")
        try:
            report = encode_clips(
                db,
                codebook_id,
                clip_ids,
                string_levels=strings,
                histogram_levels=histograms,
                only_new=new_only,
                progress=bar.update if bar else None,
                executor=workers,
            )
        finally:
            if bar:
                bar.close()
    click.echo(report.summary())
