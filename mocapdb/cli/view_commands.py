"""Seeing the motion: ``serve`` (the local web viewer) and ``view`` (one clip as a GIF or a
self-contained HTML page)."""

from __future__ import annotations

from pathlib import Path

import click

from mocapdb.cli.app import db_option, library_errors, main, open_corpus, parse_frame_range
from mocapdb.errors import MocapdbError
from mocapdb.viewer.render import export_clip


@main.command("serve")
@db_option
@click.option("--host", default="127.0.0.1", show_default=True, help="Address to listen on.")
@click.option("--port", default=8765, show_default=True, type=click.IntRange(1, 65535))
@library_errors
def serve_command(db_path, host, port):
    """A local web viewer of the corpus: clips and their labels, the skeleton playing in
    3D, segments, motion strings, similar clips and "find this motion".

    The database is opened read-only for each request, so `mocapdb run` and `mocapdb
    ingest` can write between requests; while one of them holds the file, the API answers
    503 and the pages say so.

    \b
    Example:
        mocapdb serve --db mocap.duckdb
        mocapdb serve --db mocap.duckdb --port 8080
    """
    # Imported here: the web stack costs every other command its start-up time.
    import uvicorn

    from mocapdb.viewer.app import create_app

    with open_corpus(db_path, read_only=True):
        pass  # a missing or foreign file is one error line now, not a 503 per request
    # Bound here, before "serving" is printed: a port in use is one error line, not a
    # "serving" line followed by uvicorn's bind error.
    sock = _listening_socket(host, port)
    click.echo(f"serving {Path(db_path).name} on http://{host}:{port}/ (Ctrl-C stops)", err=True)
    config = uvicorn.Config(create_app(db_path), log_level="warning")
    uvicorn.Server(config).run(sockets=[sock])


def _listening_socket(host: str, port: int):
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        family, _, _, _, address = infos[0]
        sock = socket.socket(family, socket.SOCK_STREAM)
        # As uvicorn binds: a port left in TIME_WAIT by the last server is free again.
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
    except OSError as e:
        raise MocapdbError(f"cannot listen on {host}:{port}: {e.strerror or e}") from None
    return sock


@main.command("view")
@click.argument("clip_id")
@db_option
@click.option(
    "--out",
    required=True,
    type=click.Path(dir_okay=False),
    help="FILE.gif (animated stick figure) or FILE.html (the 3D player, self-contained).",
)
@click.option("--frames", help="Frame range, e.g. 100-400 (default: the whole clip).")
@click.option(
    "--size", default=360, show_default=True, type=click.IntRange(64, 2048), help="GIF pixels."
)
@library_errors
def view_command(clip_id, db_path, out, frames, size):
    """Export one clip as an animated GIF or a self-contained HTML page.

    The GIF is a 3/4 view of the stick figure at 20-30 frames per second, with fixed axes
    and the floor as a grid; the HTML page plays the clip in 3D offline (three.js and the
    poses inlined).

    \b
    Example:
        mocapdb view 05_04 --db mocap.duckdb --out 05_04.gif
        mocapdb view 14_06 --db mocap.duckdb --out squats.html --frames 1105-1512
    """
    first, last = parse_frame_range(frames) or (None, None)
    with open_corpus(db_path, read_only=True) as db:
        poses, done = export_clip(db, clip_id, out, first=first, last=last, size=size)
    click.echo(
        f"wrote {out}: frames {poses.first}-{poses.last} every {poses.step}, "
        f"{done.frames} images in {done.seconds:.2f} s"
    )
