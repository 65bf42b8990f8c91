"""One clip as a file: an animated GIF of the stick figure, or a self-contained HTML page
with the 3D player and the poses inlined.

The GIF is drawn with Pillow straight into palette images: a stick figure needs a handful
of colours, so no frame is quantized, and a frame costs a few dozen ``ImageDraw`` calls.
(matplotlib's FuncAnimation writer redraws a figure and quantizes an RGB image per frame;
``bench/viewer.py`` runs it beside this one.) The view is a fixed 3/4 view from the front
left, orthographic, with the axes fixed over the whole clip (the figure moves across the
frame, as it moves across the floor) and the floor drawn as a grid of 0.5 m squares.

The HTML page holds everything it needs: three.js, the player's modules and the poses are
inlined (the modules as ``data:`` URLs in an import map, since one module cannot be split
across script tags), so it opens from a file, offline, and never loads anything.
"""

from __future__ import annotations

import base64
import json
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from mocapdb.corpus import Corpus
from mocapdb.viewer.poses import Poses, clip_poses, clip_row

STATIC = Path(__file__).parent / "static"
# Palette indices of the GIF.
BG, GRID, LEFT, RIGHT, CENTRE, JOINT, TEXT = range(7)
PALETTE = [
    (246, 247, 249),
    (205, 210, 219),
    (47, 111, 222),
    (217, 71, 43),
    (89, 96, 110),
    (40, 44, 54),
    (106, 114, 131),
]
GIF_RATES = (20.0, 30.0)  # frames per second a GIF is decimated to
HTML_RATE = 60.0  # frames per second the HTML export keeps: what a screen shows


@dataclass(frozen=True)
class GifView:
    """The camera and canvas of a GIF: ``yaw`` turns the figure about the vertical axis
    (degrees, 0 = seen from the front, +Z), ``pitch`` looks down on it."""

    width: int = 360
    height: int = 360
    yaw: float = 35.0
    pitch: float = 15.0
    margin: int = 14
    line_width: int = 3


@dataclass(frozen=True)
class Rendered:
    path: Path
    frames: int
    seconds: float
    size: tuple[int, int] | None = None


def gif_step(fps: float) -> int:
    """The decimation of a clip for a GIF: a rate in 20-30 frames per second whose frame
    time is a whole number of centiseconds (GIF's unit) when there is one, so the GIF plays
    at the clip's speed; else the step nearest 25 per second."""
    lo, hi = GIF_RATES
    steps = [s for s in range(1, int(fps // lo) + 2) if lo <= fps / s <= hi]
    exact = [s for s in steps if abs(100 * s / fps - round(100 * s / fps)) < 1e-6]
    if exact:
        return exact[0]
    return steps[0] if steps else max(1, round(fps / 25))


def side_of(joint: str) -> int:
    """The palette colour of a joint's bone: left blue, right red, the spine grey (ASF
    ``lfemur`` / ``rfemur`` but ``lowerback``; BVH ``LeftUpLeg``, ``CC_Base_L_Thigh``)."""
    n = joint.lower()
    if n.startswith("left") or "_l_" in n or n.endswith("_l"):
        return LEFT
    if n.startswith("right") or "_r_" in n or n.endswith("_r"):
        return RIGHT
    if n.startswith("l") and not n.startswith("lower"):
        return LEFT
    if n.startswith("r") and n != "root":
        return RIGHT
    return CENTRE


def project(points: np.ndarray, view: GifView) -> tuple[np.ndarray, np.ndarray]:
    """Orthographic 3/4 view of points (..., 3) in metres, Y up: (screen x right, screen y
    up) and depth (larger = nearer), each of shape (...)."""
    yaw, pitch = np.radians(view.yaw), np.radians(view.pitch)
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    xr = x * np.cos(yaw) + z * np.sin(yaw)
    zr = -x * np.sin(yaw) + z * np.cos(yaw)
    sy = y * np.cos(pitch) - zr * np.sin(pitch)
    depth = zr * np.cos(pitch) + y * np.sin(pitch)
    return np.stack([xr, sy], axis=-1), depth


def _floor(poses: Poses, spacing: float = 0.5) -> np.ndarray:
    """Grid lines on the floor under the whole trajectory: (n_lines, 2, 3) end points."""
    p = poses.positions
    lo, hi = p[..., [0, 2]].min(axis=(0, 1)), p[..., [0, 2]].max(axis=(0, 1))
    lo = np.floor(lo / spacing) * spacing
    hi = np.ceil(hi / spacing) * spacing
    y = float(p[..., 1].min())
    lines = []
    for gx in np.arange(lo[0], hi[0] + 1e-9, spacing):
        lines.append([[gx, y, lo[1]], [gx, y, hi[1]]])
    for gz in np.arange(lo[1], hi[1] + 1e-9, spacing):
        lines.append([[lo[0], y, gz], [hi[0], y, gz]])
    return np.array(lines, dtype=np.float64)


def render_gif(poses: Poses, out, view: GifView = GifView()) -> Rendered:
    """Write ``poses`` (already decimated: one GIF frame per served frame) as a looping GIF.

    The frame time is ``step / fps`` rounded to GIF's centiseconds. Returns the path, the
    number of frames, the seconds it took and the image size.
    """
    t0 = time.perf_counter()
    out = Path(out)
    screen, depth = project(poses.positions.astype(np.float64), view)
    floor, _ = project(_floor(poses), view)
    to_px = _fit(np.concatenate([screen.reshape(-1, 2), floor.reshape(-1, 2)]), view)
    px = to_px(screen)  # (n, J, 2) pixels
    floor_px = to_px(floor)
    parents = np.asarray(poses.parents)
    child = np.flatnonzero(parents >= 0)
    colour = [side_of(poses.joints[j]) for j in child]
    base = Image.new("P", (view.width, view.height), BG)
    base.putpalette([c for rgb in PALETTE for c in rgb])
    draw = ImageDraw.Draw(base)
    for a, b in floor_px:
        draw.line([tuple(a), tuple(b)], fill=GRID, width=1)
    frames = []
    numbers = poses.frame_numbers
    # Joint dots: smaller where a rig has many joints (a BVH hand has 15 on its own).
    r = 1 if len(poses.joints) > 60 else max(1, view.line_width - 1)
    for i in range(len(px)):
        im = base.copy()
        d = ImageDraw.Draw(im)
        p = px[i]
        # Far bones first, so the near limbs are drawn over them.
        order = np.argsort(depth[i, child] + depth[i, parents[child]])
        for k in order:
            c = child[k]
            d.line([tuple(p[parents[c]]), tuple(p[c])], fill=colour[k], width=view.line_width)
        for x, y in p:
            d.ellipse([x - r, y - r, x + r, y + r], fill=JOINT)
        d.text((6, view.height - 16), f"{poses.clip_id}  frame {numbers[i]}", fill=TEXT)
        frames.append(im)
    ms = 10 * max(2, round(100 * poses.step / poses.fps))
    frames[0].save(
        out, save_all=True, append_images=frames[1:], duration=ms, loop=0, optimize=False
    )
    return Rendered(out, len(frames), time.perf_counter() - t0, (view.width, view.height))


def _fit(points: np.ndarray, view: GifView):
    """The map from screen coordinates to pixels that fits ``points`` in the canvas, the
    same for every frame (fixed axes), aspect kept, y flipped."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = np.maximum(hi - lo, 1e-6)
    usable = np.array([view.width, view.height], float) - 2 * view.margin - [0, 12]
    scale = float(np.min(usable / span))
    centre = (lo + hi) / 2
    mid = np.array([view.width / 2, (view.height - 12) / 2])

    def to_px(xy: np.ndarray) -> np.ndarray:
        q = (xy - centre) * scale
        return np.rint(np.stack([mid[0] + q[..., 0], mid[1] - q[..., 1]], axis=-1)).astype(int)

    return to_px


# -- HTML -----------------------------------------------------------------------------------

_MODULES = {
    "three": "vendor/three.module.min.js",
    "three/addons/controls/OrbitControls.js": "vendor/OrbitControls.js",
    "mocapdb/player.js": "js/player.js",
    "mocapdb/controls.js": "js/controls.js",
}


def _data_url(path: Path) -> str:
    return "data:text/javascript;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _script_json(value) -> str:
    """JSON safe inside a ``<script>`` element: no ``</script>`` or ``<!--`` can appear."""
    return json.dumps(value, separators=(",", ":")).replace("<", "\\u003c")


def render_html(poses: Poses, out, *, title: str | None = None, segments=None) -> Rendered:
    """Write a self-contained HTML page that plays ``poses`` (the clip page's player,
    controls and, when given, its segments as a list)."""
    t0 = time.perf_counter()
    out = Path(out)
    imports = {name: _data_url(STATIC / rel) for name, rel in _MODULES.items()}
    page = (STATIC / "export.html").read_text(encoding="utf-8")
    fill = {
        "TITLE": _html_escape(title or f"{poses.clip_id} - mocapdb"),
        "STYLE": (STATIC / "css" / "viewer.css").read_text(encoding="utf-8"),
        "IMPORTMAP": _script_json({"imports": imports}),
        "POSES": _script_json(poses.as_json()),
        "SEGMENTS": _script_json(list(segments or [])),
        "MAIN": (STATIC / "js" / "export.js").read_text(encoding="utf-8"),
    }
    # One pass, so that no filled-in text is searched for placeholders again.
    page = re.sub(r"\{\{([A-Z]+)\}\}", lambda m: fill[m.group(1)], page)
    out.write_text(page, encoding="utf-8")
    return Rendered(out, len(poses.positions), time.perf_counter() - t0)


def _html_escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


# -- one clip of a corpus ---------------------------------------------------------------------


def export_clip(
    corpus: Corpus,
    clip_id: str,
    out,
    *,
    first: int | None = None,
    last: int | None = None,
    size: int = 360,
) -> tuple[Poses, Rendered]:
    """Write frames ``first..last`` of a stored clip to ``out``: a GIF (``.gif``, decimated
    by :func:`gif_step`, ``size`` pixels square) or an HTML page (``.html``, at about
    ``HTML_RATE`` frames per second, with the clip's segments of its newest segmenting
    model). Returns the poses drawn and what was written."""
    kind = Path(out).suffix.lower()
    if kind not in (".gif", ".html", ".htm"):
        raise ValueError(f"'out' must end in .gif or .html (got {str(out)!r})")
    out = corpus.check_output(out)
    row = clip_row(corpus, clip_id)
    if kind == ".gif":
        poses = clip_poses(corpus, clip_id, first=first, last=last, step=gif_step(row["fps"]))
        return poses, render_gif(poses, out, GifView(width=size, height=size))
    poses = clip_poses(corpus, clip_id, first=first, last=last, rate=HTML_RATE)
    models = corpus.q.viewer.segment_models(clip_id=clip_id)
    rows = corpus.q.viewer.clip_segments(clip_id=clip_id, model=models[0]) if models else []
    segments = [
        {"first_frame": a, "last_frame": b, "label": lab, "score": s}
        for a, b, lab, s in rows
        if b >= poses.first and a <= poses.last
    ]
    return poses, render_html(poses, out, segments=segments)
