"""A pose representation and its velocity twin (e.g. ``rotmat+heading`` and
``rotmat+heading+vel4``) from one pass over a clip's frames.

:func:`mocapdb.kernels.features.features` builds every bone's rotation matrices for each
representation it is asked for; the velocity features of a bone are the ``K``-frame
differences of its pose features (the root's are its rotation vectors over ``K`` frames), so
computing the pair together builds the matrices once. The output equals two
:func:`~mocapdb.kernels.features.features` calls.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mocapdb.kernels.features import (
    Representation,
    _columns,
    _diff,
    _encode,
    _frames,
    _root_velocity,
    features,
    wrap_degrees,
)

__all__ = ["pose_and_velocity", "velocity_twin"]


def velocity_twin(pose: Representation | str, velocity: Representation | str) -> bool:
    """Whether ``velocity`` is ``pose`` with a velocity (and ``pose`` has none): the pair
    :func:`pose_and_velocity` computes in one pass."""
    p, v = Representation.parse(pose), Representation.parse(velocity)
    return (
        p.velocity == 0
        and v.velocity > 0
        and p.angles != "portable"
        and dataclasses.replace(v, velocity=0, center=p.center) == p
    )


def pose_and_velocity(frames, layout, pose, velocity, *, dtype=np.float32):
    """``features(frames, layout, pose)`` and ``features(frames, layout, velocity)``.

    Parameters
    ----------
    frames : array-like, shape (n_frames, len(layout.columns))
    layout : SkeletonLayout
    pose, velocity : Representation or str
        A pair accepted by :func:`velocity_twin` (any other pair is computed one by one).
    dtype : numpy dtype, default float32

    Returns
    -------
    (X, parts), (V, parts_v)
        As :func:`mocapdb.kernels.features.features` returns them.
    """
    if not velocity_twin(pose, velocity):
        return features(frames, layout, pose, dtype=dtype), features(
            frames, layout, velocity, dtype=dtype
        )
    rp, rv = Representation.parse(pose), Representation.parse(velocity)
    F = _frames(frames, layout)
    encoded = {}  # bone name -> its pose block, shared by both outputs
    out = []
    for rep in (rp, rv):
        blocks, parts = [], []
        for b, names in _columns(layout, rep):
            if b.C is None and rep.velocity:
                x = np.concatenate(
                    [_root_velocity(F, b, rep), _diff(F[:, b.other_cols], rep.velocity)], 1
                )
            else:
                if b.name not in encoded:
                    encoded[b.name] = _encode(F, b, rp)
                x = encoded[b.name]
                if rep.velocity:
                    x = _diff(x, rep.velocity)
                    if rep.angles in ("wrapped", "branch"):
                        n_rot = len(b.rot_cols)
                        x[:, :n_rot] = wrap_degrees(x[:, :n_rot])
            blocks.append(x)
            parts += [b.part] * len(names)
        X = np.concatenate(blocks, axis=1) if blocks else np.zeros((len(F), 0))
        if rep.center and len(X):
            X = X - X.mean(axis=0)
        out.append((X.astype(dtype, copy=False), np.array(parts, dtype=str)))
    return out[0], out[1]
