"""Writing a stored clip back out as a file: BVH from any clip (AMC -> BVH is the common
need), AMC from an AMC clip.

AMC -> BVH keeps the ASF skeleton's joints and the motion's joint positions exactly:

- one BVH joint per ASF bone, placed at the bone's START (the end of its parent bone, or the
  root); its OFFSET is the parent bone's rest vector ``direction * length`` (0 for the
  root's children), and a leaf bone ends in an End Site at its own rest vector;
- the joint's rotation is the bone's local rotation ``L = C M Cᵀ`` (the ASF rest pose is
  the identity, so BVH's world-aligned rest frames match), written as
  ``Zrotation Yrotation Xrotation`` angles (``R = Rz Ry Rx``); the root also gets its
  translation as position channels.

So BVH joint ``b`` is where ASF bone ``b`` starts, in every frame; the round trip through
the BVH reader reproduces the joint positions (tested to 1e-4 of the skeleton's size). A
BVH clip is written as it was read (the stored rotation order undone).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mocapdb.corpus import Corpus
from mocapdb.errors import MocapdbError
from mocapdb.ingest.asf import Skeleton
from mocapdb.ingest.bvh import BvhSkeleton
from mocapdb.kernels.features import bone_matrices, matrix_to_euler
from mocapdb.pipeline.frames import Layouts, load_frames
from mocapdb.pipeline.rigs import skeleton_of

FORMATS = ("bvh", "amc")
_ORDER = "xyz"  # angles applied x, then y, then z: R = Rz Ry Rx, listed Z Y X in the file


def export_clip(corpus: Corpus, clip_id: str, fmt: str, out) -> Path:
    """Write clip ``clip_id`` as ``fmt`` (bvh or amc) to ``out``; return the path."""
    if fmt not in FORMATS:
        raise MocapdbError(f"'format' must be one of {', '.join(FORMATS)} (got {fmt!r})")
    out = corpus.check_output(out)
    row = corpus.q.corpus.clip_export_row(clip_id=clip_id)
    if row is None:
        raise MocapdbError(f"no clip {clip_id!r}")
    frames = load_frames(corpus, [clip_id])[clip_id]
    skeleton = skeleton_of(corpus, row["subject"])
    if fmt == "amc":
        if row["format"] != "amc":
            raise MocapdbError(f"clip {clip_id!r} is a BVH; AMC export needs an ASF skeleton")
        text = amc_text(skeleton, row["bone_order"], frames)
    elif isinstance(skeleton, BvhSkeleton):
        perm, _ = skeleton.stored_layout()
        text = bvh_text_of_bvh(skeleton, frames[:, np.argsort(perm)], row["fps"])
    else:
        layout = Layouts(corpus)[row["subject"]]
        text = bvh_text_of_asf(skeleton, row["bone_order"], frames, layout, row["fps"])
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as e:
        raise MocapdbError(f"cannot write {out}: {e.strerror or e}") from e
    return out


def bvh_text_of_asf(skeleton: Skeleton, bone_order, frames, layout, fps: float) -> str:
    """BVH text of an AMC motion on its ASF skeleton (see the module's docstring)."""
    L = bone_matrices(frames, layout)
    n = len(frames)
    col = {(b, d): i for i, (b, d, _) in enumerate(layout.columns)}
    children: dict[str, list] = {"root": []}
    for b in skeleton.bones:
        children.setdefault(b.parent or "root", []).append(b)
    lines, motion = ["HIERARCHY", "ROOT root", "{", "\tOFFSET 0 0 0"], []
    lines.append("\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
    t = [col.get(("root", d)) for d in ("tx", "ty", "tz")]
    motion.append(np.stack([frames[:, i] if i is not None else np.zeros(n) for i in t], 1))
    motion.append(_zyx(L.get("root"), n))

    def joint(bone, parent_vec, depth):
        pad = "\t" * depth
        lines.extend([f"{pad}JOINT {bone.name}", f"{pad}{{", f"{pad}\tOFFSET {_vec(parent_vec)}"])
        lines.append(f"{pad}\tCHANNELS 3 Zrotation Yrotation Xrotation")
        motion.append(_zyx(L.get(bone.name), n))
        vec = np.asarray(bone.direction, float) * bone.length
        kids = children.get(bone.name, [])
        for kid in kids:
            joint(kid, vec, depth + 1)
        if not kids:
            lines.extend([f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET {_vec(vec)}"])
            lines.append(f"{pad}\t}}")
        lines.append(f"{pad}}}")

    for kid in children["root"]:
        joint(kid, np.zeros(3), 1)
    lines.append("}")
    return _with_motion(lines, np.concatenate(motion, axis=1), fps)


def bvh_text_of_bvh(skeleton: BvhSkeleton, values, fps: float) -> str:
    """BVH text of a stored BVH clip, ``values`` in the file's column order."""
    lines = ["HIERARCHY"]
    kids: dict[int, list[int]] = {}
    for i, j in enumerate(skeleton.joints):
        kids.setdefault(j.parent, []).append(i)

    def joint(i, depth):
        j, pad = skeleton.joints[i], "\t" * depth
        if j.end_site:
            lines.extend([f"{pad}End Site", f"{pad}{{", f"{pad}\tOFFSET {_vec(j.offset)}"])
        else:
            head = "ROOT" if j.parent < 0 else "JOINT"
            lines.extend([f"{pad}{head} {j.name}", f"{pad}{{", f"{pad}\tOFFSET {_vec(j.offset)}"])
            lines.append(f"{pad}\tCHANNELS {len(j.channels)} {' '.join(j.channels)}")
        for k in kids.get(i, []):
            joint(k, depth + 1)
        lines.append(f"{pad}}}")

    for root in kids.get(-1, []):
        joint(root, 0)
    return _with_motion(lines, np.asarray(values, float), fps)


def amc_text(skeleton: Skeleton, bone_order, frames) -> str:
    """AMC text of a stored AMC clip (values in degrees, as stored)."""
    dofs = {b.name: b.dofs for b in skeleton.bones}
    widths = [len(skeleton.root_order) if b == "root" else len(dofs[b]) for b in bone_order]
    starts = np.concatenate([[0], np.cumsum(widths)])
    out = ["#!OML:ASF exported by mocapdb", ":FULLY-SPECIFIED", ":DEGREES"]
    for f, row in enumerate(np.asarray(frames, float), 1):
        out.append(str(f))
        for b, a, w in zip(bone_order, starts[:-1], widths, strict=True):
            out.append(b + " " + " ".join(f"{v:.9g}" for v in row[a : a + w]))
    return "\n".join(out) + "\n"


def _zyx(R, n: int) -> np.ndarray:
    """(n, 3) Z, Y, X angles (degrees) of local rotations ``R = Rz Ry Rx`` (identity if None)."""
    if R is None:
        return np.zeros((n, 3))
    return matrix_to_euler(R, _ORDER)[:, ::-1]


def _vec(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


def _with_motion(lines: list[str], values: np.ndarray, fps: float) -> str:
    lines += ["MOTION", f"Frames: {len(values)}", f"Frame Time: {1.0 / fps:.9g}"]
    body = "\n".join(" ".join(f"{v:.9g}" for v in row) for row in values)
    return "\n".join(lines) + "\n" + body + "\n"
