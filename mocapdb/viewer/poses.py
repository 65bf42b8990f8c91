"""Joint positions of a stored clip, in metres with Y up, for the viewer and the export.

The skeleton comes from its table rows (:func:`mocapdb.pipeline.rigs.stored_rig`, ASF and
BVH alike), never from the source file, which may have moved or gone since the ingest;
forward kinematics is :mod:`mocapdb.kernels.fk`. What this module adds is the viewer's
frame of reference:

- metres: Acclaim lengths are inches divided by ``:units length`` (0.45 in CMU and HDM05
  files), so a metre is ``length_unit / 0.0254`` file units. A BVH file declares no unit:
  the scale among metres, centimetres, millimetres and inches that makes the rest pose
  nearest a person's height (1.7 m) is taken, and the answer says it was guessed;
- Y up: the rig's up axis (``StoredRig.up``, found from its rest pose; Z for the iClone
  BVH exports) is turned onto +Y by a proper rotation, so the picture is not mirrored.

Frames are read from the clip's own Parquet file (``clips.frames_file``), not through the
``frames`` view: the view globs every file of the corpus, which costs more than the clip
itself on a corpus of thousands of clips. The file's ``sha256`` column must match the clip
row's, the same check the view makes.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import pyarrow.compute as pc

from mocapdb.corpus import Corpus
from mocapdb.errors import MocapdbError
from mocapdb.kernels.fk import forward_kinematics
from mocapdb.pipeline.rigs import StoredRig, stored_rig

INCH_M = 0.0254


class ClipNotFound(MocapdbError):
    """A clip id that is not in ``clips``."""


@dataclass(frozen=True)
class Poses:
    """Joint positions of frames ``first``, ``first + step``, ... ``<= last`` of a clip.

    ``positions`` has shape (n, J, 3), float32, metres, Y up (``scale_guessed``: the file
    declared no length unit, see the module docstring); ``fps`` is the clip's own rate (the
    served frames are ``step`` apart, so they play at ``fps / step``). Frames are 1-based,
    as in ``frames`` and ``segments``.
    """

    clip_id: str
    fps: float
    n_frames: int
    first: int
    last: int
    step: int
    joints: tuple[str, ...]
    parents: tuple[int, ...]
    positions: np.ndarray
    scale_guessed: bool = False

    @property
    def frame_numbers(self) -> np.ndarray:
        return np.arange(self.first, self.last + 1, self.step)[: len(self.positions)]

    def as_json(self, decimals: int = 4) -> dict:
        """What ``/api/clips/{id}/poses`` answers (and the HTML export inlines): the fields
        above with ``positions`` as one flat list ``[f0 j0 x, f0 j0 y, f0 j0 z, f0 j1 x, ...]``
        rounded to ``decimals`` (4: 0.1 mm, finer than any marker, a third of the text)."""
        return {
            "clip_id": self.clip_id,
            "fps": self.fps,
            "n_frames": self.n_frames,
            "first": self.first,
            "last": self.last,
            "step": self.step,
            "frames": len(self.positions),
            "joints": list(self.joints),
            "parents": list(self.parents),
            "units": "m",
            "units_guessed": self.scale_guessed,
            "up": "y",
            # float64 before rounding: a rounded float32 prints as 0.12340000271797180.
            "positions": np.round(self.positions.astype(np.float64), decimals).ravel().tolist(),
        }


# Proper rotations taking each possible up axis onto +Y (rows act on column vectors).
_TO_Y_UP = {
    ("y", 1): np.eye(3),
    ("y", -1): np.diag([1.0, -1.0, -1.0]),
    ("z", 1): np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),
    ("z", -1): np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
    ("x", 1): np.array([[0, -1.0, 0], [1, 0, 0], [0, 0, 1]]),
    ("x", -1): np.array([[0, 1.0, 0], [-1, 0, 0], [0, 0, 1]]),
}
_SCALES = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": INCH_M}
PERSON_M = 1.7


@dataclass(frozen=True)
class ViewRig:
    """A subject's stored rig and the map of its positions into the viewer's frame:
    ``metres = (to_y_up @ p) * scale``."""

    stored: StoredRig
    to_y_up: np.ndarray
    scale: float
    scale_guessed: bool

    def view(self, positions: np.ndarray) -> np.ndarray:
        """(..., 3) file positions -> (..., 3) float32 metres, Y up."""
        return ((positions @ self.to_y_up.T) * self.scale).astype(np.float32)


def view_rig(corpus: Corpus, subject: str) -> ViewRig:
    """The rig of a subject's stored skeleton in the viewer's frame, cached by the
    skeleton's content hash (a re-ingested, changed skeleton gets a new one)."""
    row = corpus.q.viewer.skeleton(subject=subject)
    if row is None:
        raise MocapdbError(f"no skeleton stored for subject {subject!r}")
    key = (row["content_hash"], tuple(row["bone_order"]), row["length_unit"])
    hit = _RIGS.get(key)
    if hit is None:
        stored = stored_rig(corpus, subject, row["bone_order"])
        to_y_up = _TO_Y_UP[tuple(stored.up)]
        if row["length_unit"]:
            scale, guessed = INCH_M / row["length_unit"], False
        else:
            rest = stored.rig.rest_positions() @ to_y_up.T
            height = float(np.ptp(rest[:, 1])) or 1.0
            scale = min(_SCALES.values(), key=lambda s: abs(np.log(height * s / PERSON_M)))
            guessed = True
        hit = _RIGS.put(key, ViewRig(stored, to_y_up, scale, guessed))
    return hit


class _Cache:
    """A small bounded dict shared by the server's request threads: a corpus has one
    skeleton per subject, a few hundred at most, and a rig costs a few queries to rebuild."""

    def __init__(self, size: int):
        self.size, self.items, self.lock = size, {}, threading.Lock()

    def get(self, key):
        with self.lock:
            return self.items.get(key)

    def put(self, key, value):
        with self.lock:
            if len(self.items) >= self.size:
                self.items.pop(next(iter(self.items)))
            self.items[key] = value
        return value


_RIGS = _Cache(512)


def clip_row(corpus: Corpus, clip_id: str) -> dict:
    """The ``clips`` row of ``clip_id``; :class:`ClipNotFound` when there is none."""
    row = corpus.q.viewer.clip_file(clip_id=clip_id)
    if row is None:
        raise ClipNotFound(f"no clip {clip_id!r} in the corpus")
    return row


def frame_grid(
    n_frames: int,
    fps: float,
    *,
    first: int | None = None,
    last: int | None = None,
    step: int | None = None,
    rate: float | None = None,
    anchor: int | None = None,
) -> tuple[int, int, int]:
    """(first, last, step) of the frames to serve, 1-based and inclusive, checked.

    ``step`` takes every step-th frame; ``rate`` (frames per second) instead picks the step
    that comes nearest it (a screen shows ~60, a GIF ~25). ``anchor`` is a frame the grid must
    hold: without ``first``, the grid starts at the anchor's place in it, so that a page
    opened at frame N shows frame N itself.
    """
    if step is not None and rate is not None:
        raise ValueError("give 'step' or 'rate', not both")
    if rate is not None:
        if not rate > 0:
            raise ValueError(f"'rate' must be > 0 frames per second (got {rate})")
        # Any step beyond the clip's length serves its first frame alone: no larger one
        # (rate=0.01 of a 120 fps clip would otherwise be a step of 12,000, past the limit
        # the API puts on 'step' itself).
        step = min(max(1, round(fps / rate)), max(1, n_frames))
    step = 1 if step is None else int(step)
    if step < 1:
        raise ValueError(f"'step' must be >= 1 (got {step})")
    if anchor is not None:
        if not 1 <= anchor <= n_frames:
            raise ValueError(f"'anchor' must be a frame in 1..{n_frames} (got {anchor})")
        if first is None:
            first = (anchor - 1) % step + 1
    first = 1 if first is None else int(first)
    last = n_frames if last is None else int(last)
    if not 1 <= first <= last <= n_frames:
        raise ValueError(
            f"'first' and 'last' must satisfy 1 <= first <= last <= {n_frames} "
            f"(got first={first}, last={last})"
        )
    return first, last, step


def clip_poses(
    corpus: Corpus,
    clip_id: str,
    *,
    first: int | None = None,
    last: int | None = None,
    step: int | None = None,
    rate: float | None = None,
    anchor: int | None = None,
) -> Poses:
    """Joint positions of a clip's frames on the grid of :func:`frame_grid`.

    Raises :class:`ClipNotFound` for an unknown clip, ValueError for a bad range, step or
    rate, MocapdbError when the clip's frames file is missing or does not match its row.
    """
    row = clip_row(corpus, clip_id)
    first, last, step = frame_grid(
        row["n_frames"], row["fps"], first=first, last=last, step=step, rate=rate, anchor=anchor
    )
    rig = view_rig(corpus, row["subject"])
    values = rig.stored.rig_values(_frame_values(corpus, row, first, last, step))
    positions, _ = forward_kinematics(rig.stored.rig, values)
    return Poses(
        clip_id=clip_id,
        fps=float(row["fps"]),
        n_frames=int(row["n_frames"]),
        first=first,
        last=last,
        step=step,
        joints=rig.stored.rig.joints,
        parents=tuple(int(p) for p in rig.stored.rig.parents),
        positions=rig.view(positions),
        scale_guessed=rig.scale_guessed,
    )


def _frame_values(corpus: Corpus, row: dict, first: int, last: int, step: int) -> np.ndarray:
    path = corpus.frames_dir / row["frames_file"]
    if not path.is_file():
        raise MocapdbError(
            f"clip {row['clip_id']!r}: its frames file {path} is missing "
            "(is the frames folder beside the database?)"
        )
    table = corpus.q.viewer.clip_frames(
        file=str(path), sha256=row["sha256"], first=first, last=last, step=step
    )
    expected = len(range(first, last + 1, step))
    if table.num_rows != expected:
        raise MocapdbError(
            f"clip {row['clip_id']!r}: {table.num_rows} frames in {path} for frames "
            f"{first}-{last} step {step}, expected {expected} (was the file replaced?)"
        )
    pose = table.column("pose").combine_chunks()
    width = pc.list_value_length(pose).to_numpy(zero_copy_only=False)
    if width.size and (width != width[0]).any():
        raise MocapdbError(f"clip {row['clip_id']!r}: frames of different widths in {path}")
    flat = pose.flatten().to_numpy(zero_copy_only=False)
    return flat.reshape(table.num_rows, int(width[0]) if width.size else 0)
