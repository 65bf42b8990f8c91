"""Writing one clip: its frames as a Parquet file, then its rows in one DuckDB transaction.

Order matters for a job that may be killed at any instant: the Parquet file is written under
a temporary name and renamed into place (a rename is atomic), and only then is the clip row
committed. The ``frames`` view joins files to clip rows on (clip_id, sha256), so a file with
no committed row (killed before the commit, or the old file of a replaced clip) is never
visible; :func:`sweep_orphans` deletes such files on the next run. A process kill leaves the
page cache intact, so no fsync is needed for that guarantee (a power cut is another matter).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from urllib.parse import quote

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mocapdb.corpus import Corpus
from mocapdb.errors import ParseError
from mocapdb.ingest.amc import Motion
from mocapdb.ingest.asf import Skeleton
from mocapdb.ingest.bvh import BvhSkeleton
from mocapdb.ingest.scan import ClipSource
from mocapdb.kernels.joints import BODY_PARTS, map_joints

_TMP = ".tmp-"


def frames_file_name(subject: str, clip_id: str, sha256: str) -> str:
    """Path of a clip's Parquet file relative to the frames folder: one folder per subject,
    its name percent-encoded (a subject may hold '=', '/', '*' or anything else; the view
    takes the subject from the clip row, never from the path)."""
    return f"subject={quote(subject, safe='')}/{quote(clip_id, safe='')}.{sha256[:16]}.parquet"


def write_frames(root: Path, relpath: str, clip_id: str, sha256: str, motion: Motion) -> None:
    """Write (clip_id, frame, sha256, pose) rows, frame 1..N, pose as DOUBLE[n_dofs]; an OS
    error (a full disk) is a ParseError of the clip's source, so the batch goes on."""
    src_path = motion.path
    n, d = motion.values.shape
    pose = pa.FixedSizeListArray.from_arrays(pa.array(motion.values.ravel()), d)
    table = pa.table(
        {
            "clip_id": pa.DictionaryArray.from_arrays(
                pa.array(np.zeros(n, np.int32)), pa.array([clip_id])
            ),
            "frame": pa.array(np.arange(1, n + 1, dtype=np.int32)),
            "sha256": pa.DictionaryArray.from_arrays(
                pa.array(np.zeros(n, np.int32)), pa.array([sha256])
            ),
            "pose": pose,
        }
    )
    final = root / relpath
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.with_name(final.name + _TMP + str(os.getpid()))
    try:
        pq.write_table(table, tmp, compression="snappy", use_dictionary=["clip_id", "sha256"])
        os.replace(tmp, final)
    except OSError as e:
        tmp.unlink(missing_ok=True)  # a full disk leaves no half-written file behind
        raise ParseError(src_path, None, f"cannot write its frames: {e.strerror or e}") from e


def skeleton_rows(subject: str, skeleton: Skeleton, sha256: str, bone_order) -> dict:
    """Rows of a new subject's ``skeletons``, ``skeleton_bones`` and ``skeleton_dofs``."""
    layout = skeleton.dof_layout(tuple(bone_order))
    return {
        "skeletons": [
            {
                "subject": subject,
                "name": skeleton.name,
                "source_path": skeleton.path,
                "sha256": sha256,
                "content_hash": skeleton.content_hash(),
                "angle_unit": skeleton.angle_unit,
                "length_unit": skeleton.units.get("length"),
                "mass_unit": skeleton.units.get("mass"),
                "root_order": list(skeleton.root_order),
                "root_axis": skeleton.root_axis,
                "bone_order": list(bone_order),
                "n_dofs": len(layout),
                "format": "asf",
            }
        ],
        "bones": [
            {
                "subject": subject,
                "bone": b.name,
                "bone_id": b.id,
                "parent": b.parent,
                "direction": list(b.direction),
                "length": b.length,
                "axis": list(b.axis),
                "axis_order": b.axis_order,
                "dofs": list(b.dofs),
                "limits": [list(lim) for lim in b.limits],
                "offset": None,
                "channels": None,
                "end_site": False,
            }
            for b in skeleton.bones
        ],
        "dofs": [
            {"subject": subject, "ordinal": i, "bone": bone, "dof": dof, "part": part}
            for i, (bone, dof, part) in enumerate(layout, 1)
        ],
    }


def bvh_skeleton_rows(subject: str, skeleton: BvhSkeleton, sha256: str) -> dict:
    """Rows of a BVH hierarchy's ``skeletons``, ``skeleton_bones`` and ``skeleton_dofs``:
    every joint (End Sites too) with its offset and channels, the pose laid out as
    :meth:`BvhSkeleton.stored_layout`, body parts from the canonical joint map."""
    _, layout = skeleton.stored_layout()
    root = skeleton.joints[0]
    root_dofs = [d for name, d in layout if name == root.name]
    rot_order = "".join(d[1] for d in root_dofs if d.startswith("r")).upper() or "XYZ"
    bones = []
    for i, j in enumerate(skeleton.joints):
        off = np.asarray(j.offset, float)
        norm = float(np.linalg.norm(off))
        dofs = [d for name, d in layout if name == j.name]
        order = "".join(d[1] for d in dofs if d.startswith("r")).upper()
        bones.append(
            {
                "subject": subject,
                "bone": j.name,
                "bone_id": i,
                "parent": skeleton.joints[j.parent].name if j.parent >= 0 else None,
                "direction": list(off / norm) if norm > 0 else [0.0, 0.0, 0.0],
                "length": norm,
                "axis": [0.0, 0.0, 0.0],
                "axis_order": order if len(order) == 3 else "XYZ",
                "dofs": dofs,
                "limits": [],
                "offset": list(off),
                "channels": list(j.channels),
                "end_site": j.end_site,
            }
        )
    joints_with_dofs = list(dict.fromkeys(name for name, _ in layout))
    return {
        "skeletons": [
            {
                "subject": subject,
                "name": root.name,
                "source_path": skeleton.path,
                "sha256": sha256,
                "content_hash": skeleton.content_hash(),
                "angle_unit": "deg",
                "length_unit": None,
                "mass_unit": None,
                "root_order": root_dofs,
                "root_axis": rot_order,
                "bone_order": joints_with_dofs,
                "n_dofs": len(layout),
                "format": "bvh",
            }
        ],
        "bones": bones,
        "dofs": [
            {"subject": subject, "ordinal": k, "bone": name, "dof": dof, "part": part}
            for k, (name, dof, part) in enumerate(bvh_dof_layout(skeleton), 1)
        ],
    }


def bvh_dof_layout(skeleton: BvhSkeleton) -> list[tuple[str, str, str]]:
    """(joint, dof, part) of every stored value of a BVH pose, as ``skeleton_dofs`` holds
    them (the counterpart of an ASF skeleton's ``dof_layout``): the root's position channels
    are the part ``"translation"``."""
    _, layout = skeleton.stored_layout()
    part = joint_parts(skeleton)
    root = skeleton.joints[0].name
    return [
        (name, dof, "translation" if name == root and dof.startswith("t") else part[name])
        for name, dof in layout
    ]


def layout_key(dofs) -> str:
    """The key ``clip_layouts`` (sql/job.sql) gives a skeleton's (bone, dof, part) columns,
    for a file that is not stored: the same md5 over the same text."""
    text = ",".join(f"{bone}:{dof}:{part}" for bone, dof, part in dofs)
    return hashlib.md5(text.encode()).hexdigest()


def joint_parts(skeleton: BvhSkeleton) -> dict[str, str]:
    """Body part of every joint: that of its nearest ancestor (or itself) on the canonical
    joint map; torso where the map finds none (an unknown rig still ingests)."""
    names = [j.name for j in skeleton.joints]
    mapped = {idx: BODY_PARTS[c] for c, idx in map_joints(names, required=()).items()}
    out = {}
    for i, j in enumerate(skeleton.joints):
        k = i
        while k >= 0 and k not in mapped:
            k = skeleton.joints[k].parent
        out[j.name] = mapped.get(k, "torso")
    return out


def clip_row(src: ClipSource, sha256: str, motion: Motion, relpath: str) -> dict:
    return {
        "clip_id": src.clip_id,
        "subject": src.subject,
        "corpus": src.corpus,
        "source_path": str(src.amc),
        "sha256": sha256,
        "asf_path": str(src.asf),
        "fps": src.fps,
        "n_frames": motion.n_frames,
        "n_dofs": motion.values.shape[1],
        "angle_unit": motion.angle_unit,
        "frames_file": relpath,
        "format": src.format,
    }


def commit_batch(
    corpus: Corpus,
    clips: list[dict],
    skeletons: list[dict],
    forget_labels=(),
    *,
    fps=(),
    file_stats=(),
    failures=(),
    cleared=(),
) -> None:
    """Insert (or replace) clip rows and the rows of new skeletons, forget the labels of
    replaced clips, record new frame rates ((clip_id, fps)) and file stats ((clip_id, size,
    mtime_ns, inode)) of unchanged files, failures ((path, line, message)), and forget the
    failures of ``cleared`` paths (unchanged files): one transaction.

    Each clip's frames file is already in place, so every clip is whole or absent whatever
    instant the process dies at. Batching keeps DuckDB's per-statement cost off each clip.
    """
    if not (clips or fps or file_stats or failures or cleared):
        return
    staged = {}
    if clips:
        staged["staged_clips"] = pa.Table.from_pylist(clips)
    if skeletons:
        for key in ("skeletons", "bones", "dofs"):
            rows = [r for sk in skeletons for r in sk[key]]
            staged[f"staged_{key}"] = pa.Table.from_pylist(rows)
    q = corpus.q.ingest
    with corpus.staged(**staged), corpus.transaction():
        if skeletons:
            q.insert_skeletons()
        if clips:
            corpus.q.remove.drop_derived.format(ids="staged_clips")()
            q.replace_clips()
        for clip_id in forget_labels:  # replaced by a file at another path (--replace)
            q.forget_labels(clip_id=clip_id)
        # Rare (a changed --fps, a touched file, a bad file): one statement each is enough.
        for clip_id, value in fps:
            q.set_fps(clip_id=clip_id, fps=value)
        for clip_id, size, mtime_ns, inode in file_stats:
            q.set_file_stats(clip_id=clip_id, size=size, mtime_ns=mtime_ns, inode=inode)
        for path, line, message in failures:
            q.record_failure(source_path=path, line=line, message=message)
        for path in cleared:
            q.clear_failure(source_path=path)


def sweep_orphans(corpus: Corpus) -> set[str]:
    """Delete Parquet files that no clip row points to (and temporary files), and folders
    left empty; return the frames files that remain, relative to the frames folder (a
    re-run checks its clips' files against them instead of a stat per clip)."""
    root = os.fspath(corpus.frames_dir)
    wanted = set(corpus.q.corpus.frame_files())
    present: set[str] = set()
    try:
        folders = [e for e in os.scandir(root) if e.name.startswith("subject=") and e.is_dir()]
    except FileNotFoundError:
        return present
    for folder in folders:
        names = os.listdir(folder.path)
        left = len(names)
        for name in names:
            rel = f"{folder.name}/{name}"
            if rel in wanted:
                present.add(rel)
            elif os.path.splitext(name)[1] == ".parquet" or _TMP in name:
                try:
                    os.unlink(os.path.join(folder.path, name))
                except FileNotFoundError:
                    pass
                left -= 1
        if not left:
            os.rmdir(folder.path)
    return present
