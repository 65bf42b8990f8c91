"""Pose features: raw AMC frames turned into the vectors that get vector-quantized.

A representation is a name such as ``"rotmat+heading+center"`` (:class:`Representation`):
an angle encoding, a root option, and optionally per-clip centering and a k-frame velocity.
``raw`` (= ``raw+keep``) is the paper's vector (Kadu & Kuo 2014, Sec. IV-A): the 59 values
after the root translation, as stored. Root translation is never part of a feature vector.

Conventions (Acclaim ASF/AMC, degrees, Y up)
--------------------------------------------
Matrices act on column vectors. An elementary rotation ``R_x(a)`` is right-handed
(``[[1, 0, 0], [0, cos a, -sin a], [0, sin a, cos a]]``). Euler angles are applied in the listed
order about fixed axes, so DOFs ``(rx, ry, rz)`` give ``M = R_z(rz) R_y(ry) R_x(rx)``, and an
ASF ``axis ax ay az XYZ`` gives ``C = R_z(az) R_y(ay) R_x(ax)``. A bone's local rotation is

    ``L = C M C^T``

which is the transpose of the Acclaim spec's row-vector ``L = C^-1 M C`` (``v' = v L``) and
what CMU's ``amc_to_matrix`` and AMCParser compute (``C.dot(euler2mat(...)).dot(Cinv)``): the
DOF rotation happens about the bone's own ASF axes. The root has no ASF axis: its ``L`` is
``M`` built from its rotation DOFs in ``root order`` (the root ``orientation`` is 0 in CMU and
HDM05, where the spec says the root ``axis`` token has no effect). 1- and 2-DOF bones use only
their DOFs. ``rotmat`` lists each ``L`` row-major, named ``bone.R00 ... bone.R22``.

Angle encodings
---------------
``raw``      as stored (HDM05 root angles reach +-3000 degrees).
``wrapped``  every angle folded into [-180, 180).
``branch``   wrapped, then every 3-DOF Euler triple ``(a, b, c)`` (first applied first) moved
             to the branch whose middle angle lies in [-90, 90]: ``(a + 180, 180 - b, c + 180)``
             is the same rotation for every Tait-Bryan order. 1- and 2-DOF bones have no
             second branch.
``sincos``   sin and cos of the branch-fixed angles (``bone.sin_rx``, ``bone.cos_rx``).
``rotmat``   the 9 entries of every bone's ``L``.
``portable`` not angles: canonical joint positions after forward kinematics, in the body's
             heading frame, scaled by leg length (:mod:`mocapdb.kernels.portable`), so that
             one codebook serves every rig; needs the layout's ``rig``. Root options do
             not apply; ``velK`` and ``center`` do.

Root options
------------
``keep``     the root rotation encoded like the bones.
``drop``     no root rotation.
``heading``  the turn about the vertical removed. With ``R = L_root`` (body to world),
             ``R = R_y(psi) S`` with ``psi = atan2(R02 - R20, R00 + R22)``: the twist about
             world Y of a swing-twist split, so ``S`` (the tilt) is a rotation about a
             horizontal axis, unchanged by any extra yaw ``R_y(alpha) R``, and a pure tilt
             is left as it is. ``rotmat`` gives ``S`` as 9 numbers (``root.tilt.R00``...);
             the Euler encodings give Euler angles recomputed from ``S`` in the root's DOF
             order (middle angle in [-90, 90], then encoded as the bones).

Velocity and centering
----------------------
``velK`` replaces every feature by its difference over K frames, ``f[t+K] - f[t]`` (wrapped
into [-180, 180) for ``wrapped`` and ``branch``); the last K rows repeat the last full
difference (edge padding of the output, so the output keeps n rows and the last rows are not
artificially still); a clip of n <= K frames gives zeros. The root (``keep`` or ``heading``:
they coincide, as the body-frame velocity ignores heading) becomes the rotation vector of
``R_t^T R_{t+K}``, the angular velocity in the body frame, in degrees for the degree
encodings and radians for ``sincos`` and ``rotmat`` (``root.wx.d4`` ...).
``center`` subtracts each output column's mean over the clip, last (after ``velK``).

Pure numpy, vectorized over frames (loops over bones only).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .fk import forward_kinematics
from .portable import portable_features

__all__ = [
    "ANGLES",
    "ROOTS",
    "Representation",
    "SkeletonLayout",
    "bone_matrices",
    "branch_fixed",
    "euler_to_matrix",
    "feature_names",
    "features",
    "matrix_to_euler",
    "remove_heading",
    "rotation_vector",
    "wrap_degrees",
]

ANGLES = ("raw", "wrapped", "branch", "sincos", "rotmat", "portable")
ROOTS = ("keep", "drop", "heading")
_VEL = re.compile(r"vel([1-9][0-9]*)")
_ALLOWED = (
    f"allowed: {', '.join(ANGLES)} (angles); {', '.join(ROOTS)} (root); center; "
    "vel<k> with k >= 1 (velocity)"
)
_AXIS = {"x": 0, "y": 1, "z": 2}
_ROT_DOFS = ("rx", "ry", "rz")
# Below this |cos(middle angle)| the first and last Euler angles are not separable.
_GIMBAL = 1e-12


@dataclass(frozen=True)
class Representation:
    """A named feature representation; ``str(rep)`` is its canonical name.

    The canonical name is ``angles[+root][+center][+velK]``: the angle encoding always, the
    other tokens only where they differ from the defaults (``keep``, no centering, no
    velocity), so that every representation has exactly one name.

    Examples
    --------
    >>> rep = Representation.parse("rotmat+heading+vel4")
    >>> rep.angles, rep.root, rep.center, rep.velocity
    ('rotmat', 'heading', False, 4)
    >>> str(Representation()), str(Representation.parse("rotmat+keep+vel4"))
    ('raw', 'rotmat+vel4')
    """

    angles: str = "raw"
    root: str = "keep"
    center: bool = False
    velocity: int = 0

    def __post_init__(self):
        if self.angles not in ANGLES:
            raise ValueError(f"'angles' must be one of {', '.join(ANGLES)} (got {self.angles!r})")
        if self.root not in ROOTS:
            raise ValueError(f"'root' must be one of {', '.join(ROOTS)} (got {self.root!r})")
        if not isinstance(self.center, bool):
            raise ValueError(f"'center' must be a bool (got {self.center!r})")
        v = self.velocity
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 0:
            raise ValueError(f"'velocity' must be an int >= 0 (got {v!r})")
        object.__setattr__(self, "velocity", int(v))

    @classmethod
    def parse(cls, name: str) -> Representation:
        """Parse ``"angles+root[+center][+velK]"``; tokens in any order, defaults if omitted."""
        if isinstance(name, Representation):
            return name
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"representation must be a non-empty name; {_ALLOWED} (got {name!r})")
        given: dict[str, str] = {}
        kw: dict = {}
        for tok in name.split("+"):
            if tok in ANGLES:
                key, value = "angles", tok
            elif tok in ROOTS:
                key, value = "root", tok
            elif tok == "center":
                key, value = "center", True
            elif m := _VEL.fullmatch(tok):
                key, value = "velocity", int(m.group(1))
            else:
                raise ValueError(f"representation {name!r}: unknown token {tok!r}; {_ALLOWED}")
            if key in given:
                raise ValueError(
                    f"representation {name!r}: token {tok!r} repeats the {key} "
                    f"already given by {given[key]!r}"
                )
            given[key] = tok
            kw[key] = value
        return cls(**kw)

    def __str__(self) -> str:
        toks = [self.angles]
        if self.root != "keep":
            toks.append(self.root)
        if self.center:
            toks.append("center")
        if self.velocity:
            toks.append(f"vel{self.velocity}")
        return "+".join(toks)


@dataclass(frozen=True)
class SkeletonLayout:
    """What :func:`features` needs from a skeleton.

    Parameters
    ----------
    columns : tuple of (bone, dof, part)
        One per column of the frames, in frame order; ``part`` is torso / rhand / lhand /
        rleg / lleg, or ``translation`` for the root's tx ty tz.
    root_order : tuple of str
        The root's DOFs as the ASF ``order`` line lists them (rotation order included).
    axes : tuple of (bone, (ax, ay, az) degrees, axis order)
        One per non-root bone that has columns, in column order.
    """

    columns: tuple[tuple[str, str, str], ...]
    root_order: tuple[str, ...]
    axes: tuple[tuple[str, tuple[float, float, float], str], ...]
    # For the portable representation only: the rig that poses these frames, the frame
    # columns in the rig's order, canonical joint -> rig joint, and the world's up axis.
    rig: object = field(default=None, compare=False, hash=False, repr=False)
    rig_columns: object = field(default=None, compare=False, hash=False, repr=False)
    joint_map: object = field(default=None, compare=False, hash=False, repr=False)
    up: tuple = field(default=("y", 1), compare=False, hash=False)

    def __post_init__(self):
        cols = tuple((str(b), str(d).lower(), str(p)) for b, d, p in self.columns)
        order = tuple(str(d).lower() for d in self.root_order)
        axes = tuple(
            (str(b), tuple(float(a) for a in ax), str(o).upper()) for b, ax, o in self.axes
        )
        root_dofs = tuple(d for b, d, _ in cols if b == "root")
        if root_dofs and root_dofs != order:
            raise ValueError(
                f"root columns {' '.join(root_dofs)} do not follow 'root_order' {' '.join(order)}"
            )
        known = {b for b, _, _ in axes}
        for b, ax, o in axes:
            if len(ax) != 3 or sorted(o) != ["X", "Y", "Z"]:
                raise ValueError(f"bone {b!r}: axis must be 3 angles and an order like 'XYZ'")
        missing = sorted({b for b, _, _ in cols if b != "root"} - known)
        if missing:
            raise ValueError(f"'axes' has no entry for bone(s) {', '.join(missing)}")
        object.__setattr__(self, "columns", cols)
        object.__setattr__(self, "root_order", order)
        object.__setattr__(self, "axes", axes)

    @classmethod
    def from_skeleton(cls, skeleton, bone_order) -> SkeletonLayout:
        """From a parsed :class:`~mocapdb.ingest.asf.Skeleton` and the frames' bone order."""
        bone_order = tuple(bone_order)
        axes = [
            (b.name, b.axis, b.axis_order)
            for name in bone_order
            if name != "root"
            for b in [skeleton.bone(name)]
        ]
        return cls(tuple(skeleton.dof_layout(bone_order)), tuple(skeleton.root_order), tuple(axes))

    @classmethod
    def from_rows(cls, dofs_rows, bones_rows, root_order) -> SkeletonLayout:
        """From database rows, in any order.

        ``dofs_rows``: ``(ordinal (1-based), bone, dof, part)`` as in ``skeleton_dofs``;
        ``bones_rows``: ``(bone, axis (3 degrees), axis_order, dofs)`` as in
        ``skeleton_bones``; ``root_order`` as in ``skeletons``.
        """
        dofs_rows = sorted(dofs_rows, key=lambda r: int(r[0]))
        ordinals = [int(r[0]) for r in dofs_rows]
        if ordinals != list(range(1, len(ordinals) + 1)):
            raise ValueError(f"'dofs_rows' ordinals must be 1..n without gaps (got {ordinals})")
        cols = tuple((b, d, p) for _, b, d, p in dofs_rows)
        bones = {r[0]: r for r in bones_rows}
        axes = []
        for name in dict.fromkeys(b for b, _, _ in cols):
            if name == "root":
                continue
            if name not in bones:
                raise ValueError(f"'bones_rows' has no row for bone {name!r}")
            _, axis, axis_order, dofs = bones[name]
            used = [d for b, d, _ in cols if b == name]
            if [str(d).lower() for d in dofs] != used:
                raise ValueError(
                    f"bone {name!r}: skeleton_bones lists dofs {list(dofs)}, skeleton_dofs {used}"
                )
            axes.append((name, tuple(axis), axis_order))
        return cls(cols, tuple(root_order), tuple(axes))


# -- rotation kernels -------------------------------------------------------------------------


def wrap_degrees(a) -> np.ndarray:
    """Fold angles (degrees, any shape) into [-180, 180)."""
    w = np.mod(np.asarray(a, dtype=np.float64) + 180.0, 360.0) - 180.0
    # mod can round a tiny negative up to exactly 360.
    return np.where(w >= 180.0, w - 360.0, w)


def _elementary(axis: int, rad: np.ndarray) -> np.ndarray:
    c, s = np.cos(rad), np.sin(rad)
    R = np.zeros(rad.shape + (3, 3))
    j, k = (axis + 1) % 3, (axis + 2) % 3
    R[..., axis, axis] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    R[..., k, j] = s
    R[..., j, k] = -s
    return R


def euler_to_matrix(angles, axes: str) -> np.ndarray:
    """Rotation matrices of Euler angles applied in order about fixed axes.

    Parameters
    ----------
    angles : array-like, shape (n, m)
        Degrees, column ``i`` about axis ``axes[i]``.
    axes : str, length m in 1..3
        E.g. ``"xyz"`` (gives ``R_z R_y R_x``), ``"xz"``, ``"y"``.

    Returns
    -------
    ndarray, shape (n, 3, 3), float64
    """
    a = np.radians(np.asarray(angles, dtype=np.float64))
    axes = axes.lower()
    if a.ndim != 2 or a.shape[1] != len(axes) or not 1 <= len(axes) <= 3:
        raise ValueError(f"'angles' must have shape (n, {len(axes)}) (got {a.shape})")
    R = _elementary(_AXIS[axes[0]], a[:, 0])
    for i in range(1, len(axes)):
        # R_i @ R mixes only rows j and k of R: two row updates instead of a stack of 3 x 3
        # products (numpy's batched matmul of small matrices is slow; same values to ~1e-16).
        j, k = (_AXIS[axes[i]] + 1) % 3, (_AXIS[axes[i]] + 2) % 3
        c, s = np.cos(a[:, i, None]), np.sin(a[:, i, None])
        row_j = R[:, j].copy()
        R[:, j] = c * row_j - s * R[:, k]
        R[:, k] = s * row_j + c * R[:, k]
    return R


def matrix_to_euler(R, axes: str) -> np.ndarray:
    """Inverse of :func:`euler_to_matrix`: angles in degrees, shape (n, len(axes)).

    For 3 axes the middle angle lies in [-90, 90] and the others in (-180, 180]; at gimbal
    lock the last angle is 0. For 1 or 2 axes, ``R`` must be a rotation of that form (a bone's
    own DOFs); the missing axis is taken as the middle one of a 3-axis split.
    """
    R = np.asarray(R, dtype=np.float64)
    axes = axes.lower()
    ids = [_AXIS[c] for c in axes]
    if len(ids) == 3:
        i, j, k = ids
    elif len(ids) == 2:
        i, k = ids
        j = 3 - i - k
    else:
        i = ids[0]
        j, k = (i + 1) % 3, (i + 2) % 3
    s = 1.0 if j == (i + 1) % 3 else -1.0
    cb = np.hypot(R[:, i, i], R[:, j, i])
    b = np.arctan2(-s * R[:, k, i], cb)
    ok = cb > _GIMBAL
    a = np.where(
        ok, np.arctan2(s * R[:, k, j], R[:, k, k]), np.arctan2(-s * R[:, j, k], R[:, j, j])
    )
    c = np.where(ok, np.arctan2(s * R[:, j, i], R[:, i, i]), 0.0)
    out = {3: (a, b, c), 2: (a, c), 1: (a,)}[len(ids)]
    return np.degrees(np.stack(out, axis=1))


def _fix_triple(e: np.ndarray) -> np.ndarray:
    """Wrapped (n, 3) Euler triples moved to the branch with the middle angle in [-90, 90]."""
    e = wrap_degrees(e)
    flip = np.abs(e[:, 1]) > 90.0
    alt = wrap_degrees(np.stack([e[:, 0] + 180.0, 180.0 - e[:, 1], e[:, 2] + 180.0], axis=1))
    return np.where(flip[:, None], alt, e)


def remove_heading(R) -> tuple[np.ndarray, np.ndarray]:
    """Split root rotations ``R = R_y(psi) S``; return ``(S, psi)``.

    ``psi`` (degrees, shape (n,)) is the twist about world Y; ``S`` (n, 3, 3) rotates about a
    horizontal axis, so ``remove_heading(R_y(alpha) R)[0] == S`` for every ``alpha``.
    """
    R = np.asarray(R, dtype=np.float64)
    psi = np.arctan2(R[:, 0, 2] - R[:, 2, 0], R[:, 0, 0] + R[:, 2, 2])
    return _elementary(1, -psi) @ R, np.degrees(psi)


def rotation_vector(R) -> np.ndarray:
    """Axis times angle (radians, in [0, pi]) of rotations ``R`` (n, 3, 3); shape (n, 3)."""
    R = np.asarray(R, dtype=np.float64)
    # Quaternion by the largest of (w, x, y, z) (Shepperd), stable near 180 degrees.
    tr = np.trace(R, axis1=1, axis2=2)
    d = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    big = np.argmax(d, axis=1)
    q = np.empty((len(R), 4))
    for m in range(4):
        sel = big == m
        if not sel.any():
            continue
        r = R[sel]
        if m == 0:
            w = np.sqrt(1.0 + tr[sel]) / 2.0
            v = np.stack(
                [r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], 1
            )
            q[sel] = np.column_stack([w, v / (4.0 * w[:, None])])
        else:
            i = m - 1
            j, k = (i + 1) % 3, (i + 2) % 3
            qi = np.sqrt(1.0 + 2.0 * r[:, i, i] - tr[sel]) / 2.0
            out = np.empty((sel.sum(), 4))
            out[:, 0] = (r[:, k, j] - r[:, j, k]) / (4.0 * qi)
            out[:, 1 + i] = qi
            out[:, 1 + j] = (r[:, j, i] + r[:, i, j]) / (4.0 * qi)
            out[:, 1 + k] = (r[:, k, i] + r[:, i, k]) / (4.0 * qi)
            q[sel] = out
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    norm = np.linalg.norm(q[:, 1:], axis=1)
    angle = 2.0 * np.arctan2(norm, q[:, 0])
    scale = np.where(norm > 1e-15, angle / np.where(norm > 1e-15, norm, 1.0), 2.0)
    return q[:, 1:] * scale[:, None]


# -- the layout, as index arrays --------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Bone:
    name: str
    part: str
    rot_cols: tuple[int, ...]  # columns of the frames holding rotation DOFs
    rot_axes: str  # e.g. "xyz", in DOF order
    other_cols: tuple[int, ...]  # non-rotation DOFs (never the root translation)
    C: np.ndarray | None  # None for the root
    CC: np.ndarray | None = None  # C kron C: C M C^T on M's row-major entries (see _matrix)


@lru_cache(maxsize=64)
def _bones(layout: SkeletonLayout) -> tuple[_Bone, ...]:
    axes = {b: (ax, o) for b, ax, o in layout.axes}
    out = []
    for name in dict.fromkeys(b for b, _, _ in layout.columns):
        idx = [i for i, (b, _, _) in enumerate(layout.columns) if b == name]
        rot = [i for i in idx if layout.columns[i][1] in _ROT_DOFS]
        other = [i for i in idx if i not in rot and layout.columns[i][2] != "translation"]
        if not rot and not other:
            continue
        part = layout.columns[(rot or other)[0]][2]
        C = CC = None
        if name != "root":
            ax, order = axes[name]
            vals = [[ax[_AXIS[c]] for c in order.lower()]]
            C = euler_to_matrix(vals, order)[0]
            CC = np.kron(C, C)
            C.setflags(write=False)  # cached and shared between calls
            CC.setflags(write=False)
        rot_axes = "".join(layout.columns[i][1][1] for i in rot)
        out.append(_Bone(name, part, tuple(rot), rot_axes, tuple(other), C, CC))
    return tuple(out)


def _frames(frames, layout: SkeletonLayout) -> np.ndarray:
    F = np.asarray(frames, dtype=np.float64)
    if F.ndim != 2 or F.shape[1] != len(layout.columns):
        raise ValueError(
            f"'frames' must have shape (n, {len(layout.columns)}) for this layout (got {F.shape})"
        )
    if not np.isfinite(F).all():
        raise ValueError("'frames' must be finite (got NaN or inf)")
    return F


def _matrix(F: np.ndarray, bone: _Bone, memo: dict | None = None) -> np.ndarray:
    """A bone's local rotations (n, 3, 3); kept in ``memo`` (by bone) when given, for the
    other representations of the same frames (never modified in place)."""
    key = ("matrix", bone.name)
    if memo is not None and key in memo:
        return memo[key]
    M = euler_to_matrix(F[:, bone.rot_cols], bone.rot_axes)
    if bone.C is not None:
        # C M C^T is linear in M: row-major, vec(C M C^T) = (C kron C) vec(M), one (n, 9)
        # product.
        M = (M.reshape(len(M), 9) @ bone.CC.T).reshape(-1, 3, 3)
    if memo is not None:
        memo[key] = M
    return M


def bone_matrices(frames, layout: SkeletonLayout) -> dict[str, np.ndarray]:
    """Local rotation ``L`` (n, 3, 3) float64 of every bone with rotation DOFs, root included."""
    F = _frames(frames, layout)
    return {b.name: _matrix(F, b) for b in _bones(layout) if b.rot_cols}


def branch_fixed(frames, layout: SkeletonLayout) -> np.ndarray:
    """The frames with every angle wrapped and every 3-DOF triple branch-fixed (the
    ``branch`` encoding in the frames' own layout; translations untouched). (n, d) float64."""
    F = _frames(frames, layout).copy()
    for b in _bones(layout):
        if len(b.rot_cols) == 3:
            F[:, b.rot_cols] = _fix_triple(F[:, b.rot_cols])
        elif b.rot_cols:
            F[:, b.rot_cols] = wrap_degrees(F[:, b.rot_cols])
    return F


# -- features -----------------------------------------------------------------------------------


def _columns(layout: SkeletonLayout, rep: Representation) -> list[tuple[_Bone, list[str]]]:
    """Per bone kept, the names of its output columns (shared by names and values)."""
    out = []
    sfx = f".d{rep.velocity}" if rep.velocity else ""
    for b in _bones(layout):
        root = b.name == "root"
        if root and rep.root == "drop":
            continue
        if root and rep.velocity:
            names = ["root.wx", "root.wy", "root.wz"] if b.rot_cols else []
        else:
            pre = "root.tilt" if root and rep.root == "heading" else b.name
            dofs = [layout.columns[i][1] for i in b.rot_cols]
            if root and rep.root == "heading" and len(dofs) != 3 and rep.angles != "rotmat":
                raise ValueError(
                    f"root='heading' with {rep.angles!r} needs 3 root rotation DOFs "
                    f"(got {' '.join(dofs) or 'none'})"
                )
            if not dofs:
                names = []
            elif rep.angles == "rotmat":
                names = [f"{pre}.R{r}{c}" for r in range(3) for c in range(3)]
            elif rep.angles == "sincos":
                names = [f"{pre}.{f}_{d}" for d in dofs for f in ("sin", "cos")]
            else:
                names = [f"{pre}.{d}" for d in dofs]
        names += [f"{b.name}.{layout.columns[i][1]}" for i in b.other_cols]
        out.append((b, [n + sfx for n in names]))
    return out


def feature_names(layout: SkeletonLayout, rep: Representation | str = "raw") -> np.ndarray:
    """Readable name of every column :func:`features` returns (e.g. ``"lfemur.R01"``)."""
    rep = Representation.parse(rep)
    return np.array([n for _, names in _columns(layout, rep) for n in names], dtype=str)


def _encode(F: np.ndarray, b: _Bone, rep: Representation, memo: dict | None) -> np.ndarray:
    """One bone's pose features (n, w) float64, before velocity; kept in ``memo`` when
    given (a pose representation and its velocity twin share it: the velocity features
    are its differences). Never modified in place."""
    key = ("pose", b.name, rep.angles, rep.root)
    if memo is not None and key in memo:
        return memo[key]
    x = _encode_bone(F, b, rep, memo)
    if memo is not None:
        memo[key] = x
    return x


def _encode_bone(F: np.ndarray, b: _Bone, rep: Representation, memo: dict | None) -> np.ndarray:
    blocks = []
    if b.rot_cols:
        heading = b.C is None and rep.root == "heading"
        if rep.angles == "rotmat":
            R = _matrix(F, b, memo)
            if heading:
                R = remove_heading(R)[0]
            blocks.append(R.reshape(len(F), 9))
        else:
            if heading:
                e = matrix_to_euler(remove_heading(_matrix(F, b, memo))[0], b.rot_axes)
            else:
                e = F[:, b.rot_cols]
            if rep.angles in ("branch", "sincos") and len(b.rot_cols) == 3:
                e = _fix_triple(e)
            elif rep.angles != "raw" or heading:
                # Euler angles recomputed from S already have the middle one in [-90, 90].
                e = wrap_degrees(e)
            if rep.angles == "sincos":
                r = np.radians(e)
                e = np.stack([np.sin(r), np.cos(r)], axis=2).reshape(len(F), -1)
            blocks.append(e)
    blocks.append(F[:, b.other_cols])
    return np.concatenate(blocks, axis=1)


def _diff(X: np.ndarray, k: int) -> np.ndarray:
    n = len(X)
    if n <= k:
        return np.zeros_like(X)
    D = X[k:] - X[:-k]
    return np.concatenate([D, np.repeat(D[-1:], k, axis=0)])


def _root_velocity(F: np.ndarray, b: _Bone, rep: Representation, memo: dict | None):
    k, n = rep.velocity, len(F)
    if not b.rot_cols:
        return np.zeros((n, 0))
    if n <= k:
        w = np.zeros((n, 3))
    else:
        R = _matrix(F, b, memo)
        w = rotation_vector(np.swapaxes(R[:-k], 1, 2) @ R[k:])
        w = np.concatenate([w, np.repeat(w[-1:], k, axis=0)])
    return w if rep.angles in ("sincos", "rotmat") else np.degrees(w)


def features(
    frames, layout: SkeletonLayout, rep: Representation | str = "raw", *, dtype=np.float32
) -> tuple[np.ndarray, np.ndarray]:
    """Feature vectors of one clip's frames.

    Parameters
    ----------
    frames : array-like, shape (n_frames, len(layout.columns))
        The AMC values, degrees, laid out as ``layout.columns`` (root translation included).
    layout : SkeletonLayout
    rep : Representation or str
        E.g. ``"raw"`` (the paper's 59 values) or ``"rotmat+heading+center"``.
    dtype : numpy dtype, default float32

    Returns
    -------
    X : ndarray, shape (n_frames, n_features)
    parts : ndarray of str, shape (n_features,)
        Body part of each column (torso, incl. the root rotation, rhand, lhand, rleg, lleg);
        ``X[:, parts == "rleg"]`` is the right-leg part vector, ``X`` the full body.
    """
    return _features(_frames(frames, layout), layout, Representation.parse(rep), dtype, None)


def features_each(
    frames, layout: SkeletonLayout, reps, *, dtype=np.float32
) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`features` of one clip's frames for each representation of ``reps``, the
    same arrays bit for bit; the frames are checked once, each bone's rotation matrices
    computed once, and each bone's pose block once per (angles, root) encoding, so a pose
    representation and its velocity twin (``rotmat+heading+center``,
    ``rotmat+heading+vel4``: what a model reads) cost little more than one."""
    F, memo = _frames(frames, layout), {}
    return [_features(F, layout, Representation.parse(r), dtype, memo) for r in reps]


def _features(F, layout: SkeletonLayout, rep: Representation, dtype, memo: dict | None):
    if rep.angles == "portable":
        return _portable(F, layout, rep, dtype, memo)
    blocks, parts = [], []
    for b, names in _columns(layout, rep):
        if b.C is None and rep.velocity:
            x = np.concatenate(
                [_root_velocity(F, b, rep, memo), _diff(F[:, b.other_cols], rep.velocity)], 1
            )
        else:
            x = _encode(F, b, rep, memo)
            if rep.velocity:
                d = _diff(x, rep.velocity)
                if rep.angles in ("wrapped", "branch"):
                    n_rot = len(b.rot_cols)
                    d[:, :n_rot] = wrap_degrees(d[:, :n_rot])
                x = d
        blocks.append(x)
        parts += [b.part] * len(names)
    X = np.concatenate(blocks, axis=1) if blocks else np.zeros((len(F), 0))
    if rep.center and len(X):
        X = X - X.mean(axis=0)
    return X.astype(dtype, copy=False), np.array(parts, dtype=str)


def _portable(F: np.ndarray, layout: SkeletonLayout, rep: Representation, dtype, memo):
    if layout.rig is None:
        raise ValueError("the portable representation needs the skeleton's rig in the layout")
    # The joint positions once per clip: forward kinematics is most of a portable
    # representation's cost, and a model reads two (pose and velocity).
    positions = None if memo is None else memo.get(("positions",))
    if positions is None:
        positions, _ = forward_kinematics(layout.rig, F[:, layout.rig_columns])
        if memo is not None:
            memo[("positions",)] = positions
    return portable_features(
        positions,
        dict(layout.joint_map),
        layout.up,
        velocity=rep.velocity,
        center=rep.center,
        dtype=dtype,
    )
