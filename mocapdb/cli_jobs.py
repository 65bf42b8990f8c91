"""CLI commands of the model-side jobs: train, label, evaluate, similar, subclip, run.

Registered on the ``mocapdb`` group defined in :mod:`mocapdb.cli` (which imports this module
at its end); library errors become CLI errors here too, through ``library_errors``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from mocapdb.cli import db_option, format_table, library_errors, main
from mocapdb.db import connect


@main.command()
@db_option
@click.option("--model", required=True, help="Name to store the model under.")
@click.option(
    "--method",
    type=click.Choice(["improved", "D", "C", "B", "A"]),
    default="improved",
    show_default=True,
    help="improved (this project's model) or one of the paper's Methods A-D.",
)
@click.option("--labels-source", help="Train on this label source only (default: all labels).")
@click.option("--random-state", default=0, show_default=True, type=int)
@library_errors
def train(db_path, model, method, labels_source, random_state):
    """Train a classifier on the labelled clips and store it in the database.

    \b
    Example:
        mocapdb train --db mocap.duckdb --labels-source hdm05 --model hdm05
        mocapdb train --db mocap.duckdb --labels-source hdm05 --method D --model paper-d
    """
    from mocapdb.train import train_model

    con = connect(db_path)
    try:
        r = train_model(
            con,
            db_path,
            model,
            method=method,
            labels_source=labels_source,
            random_state=random_state,
        )
    finally:
        con.close()
    click.echo(
        f"model {r.model} ({r.method}): {r.n_clips} clips, {len(r.classes)} classes, "
        f"fitted in {r.fit_seconds:.1f} s; codebooks {', '.join(r.codebook_ids)}"
    )


@main.command()
@db_option
@click.option("--model", required=True, help="A model stored by `mocapdb train`.")
@click.option("--clips-query", help="SQL returning clip_id: the clips to label (default: all).")
@library_errors
def label(db_path, model, clips_query):
    """Label clips with a stored model: writes the scores and predictions tables.

    \b
    Example:
        mocapdb label --db mocap.duckdb --model hdm05
        mocapdb query --db mocap.duckdb "SELECT clip_id, label, confidence FROM predictions
            WHERE model = 'hdm05' AND label = 'squat1Reps' ORDER BY confidence DESC"
    """
    from mocapdb.corpus import clips_from_query
    from mocapdb.train import label_clips

    con = connect(db_path)
    try:
        r = label_clips(con, db_path, model, clips_from_query(con, clips_query))
    finally:
        con.close()
    shown = ", ".join(f"{k} {v}" for k, v in r.counts.items())
    click.echo(f"model {r.model}: labelled {r.n_clips} clips ({shown})")


@main.command()
@db_option
@click.option("--protocol", type=click.Choice(["cv5", "xsub", "loso"]), required=True)
@click.option("--labels-source", help="Evaluate on this label source (default: all labels).")
@click.option(
    "--test-subjects", default="mm,tr", show_default=True, help="Test subjects of --protocol xsub."
)
@click.option("--seeds", default="0", show_default=True, help="Comma-separated random seeds.")
@click.option(
    "--out", type=click.Path(file_okay=False), help="Folder for report.json and confusion.png."
)
@click.option("--no-paper", is_flag=True, help="Only the default model, not Methods A-D.")
@click.option("--quiet", "-q", is_flag=True, help="No progress lines.")
@library_errors
def evaluate(db_path, protocol, labels_source, test_subjects, seeds, out, no_paper, quiet):
    """Evaluate every method and setting on the folds of a protocol.

    cv5: the paper's stratified 5-fold CV; xsub: train on the other subjects, test on
    --test-subjects; loso: leave one subject out. Every fit sees training clips only.

    \b
    Example:
        mocapdb evaluate --db mocap.duckdb --protocol xsub --labels-source hdm05 --out eval/
    """
    from mocapdb.evaluate import evaluate as run
    from mocapdb.evaluate import format_report

    con = connect(db_path)
    try:
        report = run(
            con,
            protocol,
            source=labels_source,
            test_subjects=tuple(s.strip() for s in test_subjects.split(",")),
            seeds=tuple(int(s) for s in seeds.split(",")),
            out=out,
            paper=not no_paper,
            progress=None if quiet else (lambda m: click.echo(m, err=True)),
        )
    finally:
        con.close()
    click.echo(format_report(report))
    if out:
        click.echo(f"wrote {Path(out) / 'report.json'} and {Path(out) / 'confusion.png'}")


@main.command()
@click.argument("query")
@db_option
@click.option("-k", "k", default=10, show_default=True, type=click.IntRange(1))
@click.option("--level", default=12, show_default=True, type=click.IntRange(1, 31))
@click.option("--codebook", "codebook_id", help="Codebook set (default: the newest with strings).")
@click.option("--measure", type=click.Choice(["srp", "mlm"]), default="srp", show_default=True)
@click.option("--asf", type=click.Path(dir_okay=False), help="Skeleton of an AMC file query.")
@click.option(
    "--model",
    help="Rank by this (improved) model's histogram representation instead of strings.",
)
@library_errors
def similar(query, db_path, k, level, codebook_id, measure, asf, model):
    """Clips most similar to QUERY (a clip id, or an AMC file not in the corpus).

    Ranks by the paper's motion-string similarity (SRP, or MLM) at one level; with --model,
    by the Hellinger affinity of the model's pose and velocity histograms (best on HDM05).

    \b
    Example:
        mocapdb similar HDM_mm_squat1Reps_037_120 --db mocap.duckdb -k 5
        mocapdb similar ~/new_take.amc --asf ~/actor.asf --db mocap.duckdb --level 10
        mocapdb similar 13_30 --db mocap.duckdb --model hdm05
    """
    from mocapdb.retrieval import similar as rank

    con = connect(db_path)
    try:
        if model is not None:
            from mocapdb.histogram_retrieval import similar_by_model

            found = similar_by_model(con, db_path, model, query, k=k, asf=asf)
            click.echo(
                format_table(
                    ["rank", "clip_id", "affinity"],
                    [(h.rank, h.clip_id, h.affinity) for h in found],
                )
            )
            return
        hits = rank(con, query, k=k, level=level, codebook_id=codebook_id, measure=measure, asf=asf)
    finally:
        con.close()
    click.echo(
        format_table(
            ["rank", "clip_id", "srp", "mlm", "l", "t"],
            [(h.rank, h.clip_id, h.srp, h.mlm, h.l, h.t) for h in hits],
        )
    )


@main.command()
@click.argument("query")
@db_option
@click.option("--frames", help="Frame range of the query clip, e.g. 100-400 (default: all).")
@click.option("--level", default=12, show_default=True, type=click.IntRange(1, 31))
@click.option("--codebook", "codebook_id", help="Codebook set (default: the newest with strings).")
@click.option(
    "--min-length",
    default=3,
    show_default=True,
    type=click.IntRange(1),
    help="Shortest match, in runs of codewords.",
)
@click.option("-k", "limit", default=20, show_default=True, type=click.IntRange(1))
@click.option("--asf", type=click.Path(dir_okay=False), help="Skeleton of an AMC file query.")
@library_errors
def subclip(query, db_path, frames, level, codebook_id, min_length, limit, asf):
    """Where in the corpus does a motion like QUERY occur? (clip id or AMC file)

    Every (clip, first frame, last frame) whose motion string shares a long run of codewords
    with the query, longest first, from one generalized suffix array over the corpus.

    \b
    Example:
        mocapdb subclip 13_30 --frames 100-400 --db mocap.duckdb -k 10
    """
    from mocapdb.subclips import find_subclips

    rng = None
    if frames:
        a, _, b = frames.partition("-")
        try:
            rng = (int(a), int(b))
        except ValueError:
            raise click.BadParameter(f"expected --frames like 100-400 (got {frames!r})") from None
    con = connect(db_path)
    try:
        hits = find_subclips(
            con,
            query,
            frames=rng,
            level=level,
            codebook_id=codebook_id,
            min_length=min_length,
            limit=limit,
            asf=asf,
        )
    finally:
        con.close()
    click.echo(
        format_table(
            ["clip_id", "first_frame", "last_frame", "runs"],
            [(h.clip_id, h.first_frame, h.last_frame, h.length) for h in hits],
        )
    )


EXAMPLE_QUERIES = (
    (
        "Predicted classes per corpus",
        "SELECT c.corpus, p.label, count(*) AS clips, round(avg(p.confidence), 2) AS confidence "
        "FROM predictions p JOIN clips c USING (clip_id) WHERE p.model = $model "
        "GROUP BY ALL ORDER BY c.corpus, clips DESC LIMIT 12",
    ),
    (
        "Segments of the longest clip (two-stage segmenter)",
        "SELECT clip_id, first_frame, last_frame, label, round(score, 2) AS score FROM segments "
        "WHERE model = $model AND clip_id = (SELECT clip_id FROM clips "
        "ORDER BY n_frames DESC, clip_id LIMIT 1) ORDER BY first_frame LIMIT 8",
    ),
    (
        "Nearest neighbours of one clip (neighbors table)",
        "SELECT clip_id, rank, neighbor_id, round(srp, 1) AS srp FROM neighbors "
        "WHERE codebook_id = $model || ':strings' AND clip_id = (SELECT min(clip_id) FROM clips) "
        "ORDER BY rank LIMIT 5",
    ),
    (
        "Clips like the first squat of actor mm, by the model's clip vectors",
        "SELECT m.clip_id, round(list_dot_product(q.vector, m.vector), 3) AS affinity "
        "FROM clip_vectors q JOIN clip_vectors m USING (model) WHERE q.model = $model "
        "AND q.clip_id = (SELECT min(clip_id) FROM clips WHERE clip_id LIKE 'HDM_mm_squat%') "
        "AND m.clip_id <> q.clip_id ORDER BY affinity DESC LIMIT 5",
    ),
    (
        "Where does a motion like frames 100-400 of the longest clip occur (sub-clip index)",
        "SELECT unnest(subclip_search($model || ':strings', 12, motion_query(q.clip_id, 100, 400, "
        "$model || ':strings', 12), q.clip_id, 5), recursive := true) FROM (SELECT clip_id "
        "FROM clips ORDER BY n_frames DESC, clip_id LIMIT 1) q",
    ),
)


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
    type=click.Choice(["improved", "D", "C", "B", "A"]),
    default="improved",
    show_default=True,
)
@click.option("--quiet", "-q", is_flag=True, help="Only the summary.")
@library_errors
def run_command(sources, db_path, model, labels_csv, label_column, labels_source, method, quiet):
    """The scheduled job: ingest new files, (train,) encode, label, refresh neighbours.

    Safe from cron: a second concurrent run exits at once (the database is locked), a
    re-run with nothing new does nothing, and a killed run is completed by the next one.

    \b
    Example:
        mocapdb run ../shared/data --db mocap.duckdb --model hdm05 \\
            --labels ../shared/data/hdm05/labels.csv --labels-source hdm05
    """
    from mocapdb.job import run_job

    con = connect(db_path)
    try:
        report = run_job(
            con,
            db_path,
            sources,
            model,
            labels_csv=labels_csv,
            label_column=label_column,
            labels_source=labels_source,
            method=method,
            progress=None if quiet else (lambda m: click.echo(m, err=True)),
        )
        click.echo(
            f"done in {report.seconds:.1f} s: "
            + "; ".join(s for s in report.steps if not s.startswith("failed"))
        )
        if not quiet:
            for title, sql in EXAMPLE_QUERIES:
                cur = con.execute(sql, {"model": model})
                cols = [d[0] for d in cur.description]
                click.echo(f"\n-- {title}\n{sql}\n" + format_table(cols, cur.fetchall()))
    finally:
        con.close()
    if not report.ingest_ok:
        sys.exit(1)
