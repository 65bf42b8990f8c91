"""Query-by-example commands: ``similar`` and ``subclip``."""

from __future__ import annotations

import click

from mocapdb.cli.app import (
    db_option,
    echo_rows,
    json_option,
    library_errors,
    main,
    open_corpus,
    parse_frame_range,
)
from mocapdb.pipeline.codebooks import MAX_DEPTH
from mocapdb.pipeline.search import find_subclips, similar, similar_by_model

ASF_HELP = (
    "Skeleton of an AMC file query that the CMU/HDM05 naming rules pair with none (as for "
    "ingest, another skeleton than the one they pair it with is refused)."
)


@main.command("similar")
@click.argument("query")
@db_option
@click.option("-k", "k", default=10, show_default=True, type=click.IntRange(1))
@click.option("--level", default=12, show_default=True, type=click.IntRange(1, MAX_DEPTH))
@click.option("--codebook", "codebook_id", help="Codebook set (default: the newest with strings).")
@click.option("--measure", type=click.Choice(["srp", "mlm"]), default="srp", show_default=True)
@click.option("--asf", type=click.Path(dir_okay=False), help=ASF_HELP)
@click.option(
    "--model",
    help="Rank by this (improved) model's histogram representation instead of strings.",
)
@json_option
@library_errors
def similar_command(query, db_path, k, level, codebook_id, measure, asf, model, as_json):
    """Clips most similar to QUERY (a clip id, or an AMC or BVH file not in the corpus).

    Ranks by the paper's motion-string similarity (SRP, or MLM) at one level; with --model,
    by the Hellinger affinity of the model's pose and velocity histograms (best on HDM05).

    \b
    Example:
        mocapdb similar HDM_mm_squat1Reps_037_120 --db mocap.duckdb -k 5
        mocapdb similar ~/new_take.amc --asf ~/actor.asf --db mocap.duckdb --level 10
        mocapdb similar 13_30 --db mocap.duckdb --model hdm05
        mocapdb similar take.bvh --db mocap.duckdb --codebook portable --json
    """
    with open_corpus(db_path, read_only=True) as db:
        if model is not None:
            found = similar_by_model(db, model, query, k=k, asf=asf)
            rows = [(h.rank, h.clip_id, h.affinity) for h in found]
            echo_rows(["rank", "clip_id", "affinity"], rows, as_json)
            return
        hits = similar(
            db, query, k=k, level=level, codebook_id=codebook_id, measure=measure, asf=asf
        )
    rows = [(h.rank, h.clip_id, h.srp, h.mlm, h.l, h.t) for h in hits]
    echo_rows(["rank", "clip_id", "srp", "mlm", "l", "t"], rows, as_json)


@main.command("subclip")
@click.argument("query")
@db_option
@click.option("--frames", help="Frame range of the query clip, e.g. 100-400 (default: all).")
@click.option("--level", default=12, show_default=True, type=click.IntRange(1, MAX_DEPTH))
@click.option("--codebook", "codebook_id", help="Codebook set (default: the newest with strings).")
@click.option(
    "--min-length",
    default=3,
    show_default=True,
    type=click.IntRange(1),
    help="Shortest match, in runs of codewords.",
)
@click.option("-k", "limit", default=20, show_default=True, type=click.IntRange(1))
@click.option("--asf", type=click.Path(dir_okay=False), help=ASF_HELP)
@json_option
@library_errors
def subclip_command(query, db_path, frames, level, codebook_id, min_length, limit, asf, as_json):
    """Where in the corpus does a motion like QUERY occur? (clip id, AMC or BVH file)

    Every (clip, first frame, last frame) whose motion string shares a long run of codewords
    with the query, longest first, from one generalized suffix array over the corpus.

    \b
    Example:
        mocapdb subclip 13_30 --frames 100-400 --db mocap.duckdb -k 10
    """
    rng = parse_frame_range(frames)
    with open_corpus(db_path) as db:
        hits = find_subclips(
            db,
            query,
            frames=rng,
            level=level,
            codebook_id=codebook_id,
            min_length=min_length,
            limit=limit,
            asf=asf,
        )
    rows = [(h.clip_id, h.first_frame, h.last_frame, h.length) for h in hits]
    echo_rows(["clip_id", "first_frame", "last_frame", "runs"], rows, as_json)
