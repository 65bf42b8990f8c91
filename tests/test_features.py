"""Tests of the pose features (mocapdb.kernels.features), mostly on real HDM05 and CMU clips."""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from mocapdb.ingest.amc import read_amc
from mocapdb.ingest.asf import read_asf
from mocapdb.kernels import features as feat
from mocapdb.kernels.features import ANGLES as ALL_ANGLES
from mocapdb.kernels.features import (
    ROOTS,
    Representation,
    SkeletonLayout,
    bone_matrices,
    branch_fixed,
    euler_to_matrix,
    feature_names,
    features,
    matrix_to_euler,
    remove_heading,
    rotation_vector,
    wrap_degrees,
)
from mocapdb.pipeline.clip_store import skeleton_rows

# The angle encodings of one skeleton's bones; `portable` (FK positions) is tested in
# tests/test_formats.py, since it needs a rig.
ANGLES = tuple(a for a in ALL_ANGLES if a != "portable")

ALL_REPS = [
    Representation(a, r, c, v)
    for a, r, c, v in itertools.product(ANGLES, ROOTS, (False, True), (0, 1, 4))
]
# Both humeri are on the other Euler branch in every frame, and root angles reach 707 deg.
HDM_CLIP = ("HDM_mm.asf", "HDM_mm_squat1Reps_037_120.amc")
CMU_CLIP = ("02.asf", "02_01.amc")


def _load(data_dir: Path, corpus: str, asf: str, amc: str):
    sk = read_asf(data_dir / corpus / "asf" / asf)
    m = read_amc(data_dir / corpus / "amc" / amc, sk)
    return sk, m, SkeletonLayout.from_skeleton(sk, m.bone_order)


@pytest.fixture(scope="module")
def hdm(data_dir):
    return _load(data_dir, "hdm05", *HDM_CLIP)


@pytest.fixture(scope="module", params=["hdm05", "cmu"])
def clip(request, data_dir):
    """(skeleton, motion, layout) of one real clip of each corpus."""
    asf, amc = HDM_CLIP if request.param == "hdm05" else CMU_CLIP
    return _load(data_dir, request.param, asf, amc)


def _cols(layout, bone, rot_only=True):
    return [
        i
        for i, (b, d, _) in enumerate(layout.columns)
        if b == bone and (d[0] == "r" or not rot_only)
    ]


def _with_root(frames, layout, R):
    """The frames with the root rotation replaced by the matrices R (n, 3, 3)."""
    out = np.array(frames, dtype=np.float64)
    idx = _cols(layout, "root")
    axes = "".join(layout.columns[i][1][1] for i in idx)
    out[:, idx] = matrix_to_euler(R, axes)
    return out


def test_module_is_pure_numpy():
    tree = ast.parse(Path(feat.__file__).read_text())
    imported = {
        a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    imported |= {
        n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module
    }
    assert not imported & {"duckdb", "sklearn", "scipy", "mocapdb"}


# -- angle encodings -------------------------------------------------------------------------


def test_raw_is_the_59_values_after_translation(clip):
    _, m, layout = clip
    X, parts = features(m.values, layout, "raw")
    assert X.dtype == np.float32 and X.shape == (m.n_frames, 59)
    np.testing.assert_array_equal(X, m.values[:, 3:].astype(np.float32))
    assert list(parts) == [p for _, _, p in layout.columns[3:]]
    assert list(feature_names(layout, "raw")) == [f"{b}.{d}" for b, d, _ in layout.columns[3:]]
    assert set(parts) == {"torso", "rhand", "lhand", "rleg", "lleg"}
    assert parts[0] == "torso"  # the root rotation belongs to the torso


def test_wrapped_range_and_equal_modulo_360(hdm):
    _, m, layout = hdm
    assert np.abs(m.values[:, 3:6]).max() > 360  # the clip does need folding
    X, _ = features(m.values, layout, "wrapped", dtype=np.float64)
    assert X.min() >= -180 and X.max() < 180
    turns = (X - m.values[:, 3:]) / 360
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-12)


def test_wrap_degrees_edges():
    np.testing.assert_array_equal(
        wrap_degrees([-180.0, 180.0, 540.0, -190.0, 3000.0, -3000.0]),
        [-180, -180, -180, 170, 120, -120],
    )
    # Just below -180 and +180, where the modulo can round to exactly 360.
    tiny = wrap_degrees([np.nextafter(-180.0, -1e9), np.nextafter(180.0, 0), -1e-20, -540 - 1e-13])
    assert tiny.min() >= -180 and tiny.max() < 180


def test_branch_keeps_rotations_and_puts_middle_angles_in_range(clip):
    _, m, layout = clip
    B = branch_fixed(m.values, layout)
    before, after = bone_matrices(m.values, layout), bone_matrices(B, layout)
    assert before.keys() == after.keys()
    for bone in before:
        np.testing.assert_allclose(after[bone], before[bone], atol=1e-9, err_msg=bone)
        idx = _cols(layout, bone)
        assert B[:, idx].min() >= -180 and B[:, idx].max() < 180
        if len(idx) == 3:
            assert np.abs(B[:, idx[1]]).max() <= 90, bone
    np.testing.assert_array_equal(B[:, :3], m.values[:, :3])  # translation untouched
    X, _ = features(m.values, layout, "branch", dtype=np.float64)
    np.testing.assert_array_equal(X, B[:, 3:])


def test_hdm05_humerus_and_femur_need_the_branch_fix(data_dir):
    """Measured: 1-31% of humerus frames per actor and 0-12% of femur frames are on the
    branch with |middle angle| > 90; mostly whole clips (the Euler solver kept its start)."""
    asf_dir, amc_dir = data_dir / "hdm05" / "asf", data_dir / "hdm05" / "amc"
    shares = {}
    for asf in sorted(asf_dir.glob("HDM_*.asf")):
        actor = asf.stem[4:]
        sk = read_asf(asf)
        flipped = {"humerus": 0, "femur": 0}
        n = 0
        for amc in sorted(amc_dir.glob(f"HDM_{actor}_*.amc")):
            m = read_amc(amc, sk)
            layout = SkeletonLayout.from_skeleton(sk, m.bone_order)
            B = branch_fixed(m.values, layout)
            n += m.n_frames
            for seg in flipped:
                for bone in ("l" + seg, "r" + seg):
                    mid = _cols(layout, bone)[1]
                    flipped[seg] += int((np.abs(wrap_degrees(m.values[:, mid])) > 90).sum())
                    assert np.abs(B[:, mid]).max() <= 90
        shares[actor] = {seg: k / (2 * n) for seg, k in flipped.items()}
    assert len(shares) == 5
    assert all(s["humerus"] > 0.005 for s in shares.values()), shares
    assert sum(s["femur"] > 0 for s in shares.values()) >= 2, shares
    assert max(s["humerus"] for s in shares.values()) < 0.6, shares


def test_sincos_is_sin_and_cos_of_branch_angles(hdm):
    _, m, layout = hdm
    X, parts = features(m.values, layout, "sincos", dtype=np.float64)
    B = np.radians(branch_fixed(m.values, layout)[:, 3:])
    np.testing.assert_allclose(X[:, 0::2], np.sin(B), atol=1e-12)
    np.testing.assert_allclose(X[:, 1::2], np.cos(B), atol=1e-12)
    assert list(feature_names(layout, "sincos")[:2]) == ["root.sin_rx", "root.cos_rx"]
    assert len(parts) == 118


def test_rotmat_matrices_are_rotations(clip):
    _, m, layout = clip
    X, parts = features(m.values, layout, "rotmat", dtype=np.float64)
    n_bones = len({b for b, d, _ in layout.columns if d[0] == "r"})
    assert X.shape == (m.n_frames, 9 * n_bones)
    R = X.reshape(m.n_frames, n_bones, 3, 3)
    np.testing.assert_allclose(
        R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    names = list(feature_names(layout, "rotmat"))
    assert "lfemur.R01" in names and "ltibia.R22" in names and "lfoot.R12" in names
    assert parts[names.index("lfemur.R01")] == "lleg"


def test_euler_matrix_round_trip_in_each_bones_dof_order(clip):
    _, m, layout = clip
    for bone in bone_matrices(m.values, layout):
        idx = _cols(layout, bone)
        axes = "".join(layout.columns[i][1][1] for i in idx)
        M = euler_to_matrix(m.values[:, idx], axes)
        back = euler_to_matrix(matrix_to_euler(M, axes), axes)
        np.testing.assert_allclose(back, M, atol=1e-9, err_msg=bone)


@settings(max_examples=60, deadline=None)
@given(
    axes=st.sampled_from(["".join(p) for n in (1, 2, 3) for p in itertools.permutations("xyz", n)]),
    angles=hnp.arrays(np.float64, (8, 3), elements=st.floats(-720, 720)),
)
def test_euler_round_trip_and_second_branch(axes, angles):
    a = angles[:, : len(axes)]
    R = euler_to_matrix(a, axes)
    np.testing.assert_allclose(euler_to_matrix(matrix_to_euler(R, axes), axes), R, atol=1e-9)
    if len(axes) == 3:
        other = a + [180.0, 0.0, 180.0]
        other[:, 1] = 180.0 - a[:, 1]
        np.testing.assert_allclose(euler_to_matrix(other, axes), R, atol=1e-9)
        assert np.abs(matrix_to_euler(R, axes)[:, 1]).max() <= 90


def test_euler_convention_is_fixed_axes_applied_in_order():
    # DOFs "rx ry rz" mean R_z R_y R_x acting on column vectors (scipy's extrinsic "xyz").
    transform = pytest.importorskip("scipy.spatial.transform")
    a = np.random.default_rng(0).uniform(-180, 180, (50, 3))
    for axes in ("xyz", "zyx", "yzx"):
        ref = transform.Rotation.from_euler(axes, a, degrees=True).as_matrix()
        np.testing.assert_allclose(euler_to_matrix(a, axes), ref, atol=1e-12)


def test_local_matrix_is_C_M_Ct_so_the_knee_is_a_hinge(clip):
    """L = C M C^T rotates about the bone's own ASF axis: the tibia's rx turns about C e_x,
    which the ASF makes perpendicular to the tibia. The other order (C^T M C) would tilt that
    axis 40 degrees and swing the shin around a cone."""
    sk, m, layout = clip
    L = bone_matrices(m.values, layout)
    for bone in ("ltibia", "rtibia"):
        b = sk.bone(bone)
        w = rotation_vector(L[bone])
        bent = np.linalg.norm(w, axis=1) > np.radians(10)
        assert bent.any()
        axis = w[bent] / np.linalg.norm(w[bent], axis=1, keepdims=True)
        assert np.abs(axis @ np.array(b.direction)).max() < 1e-5
        C = euler_to_matrix([b.axis], b.axis_order)[0]
        assert abs((C.T @ [1.0, 0, 0]) @ np.array(b.direction)) > 0.5


def test_rotation_vector_is_axis_times_angle():
    rng = np.random.default_rng(1)
    axis = rng.normal(size=(200, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0, np.pi, 200)
    angle[:3] = [0.0, 1e-9, np.pi]
    v = axis * angle[:, None]
    # Rodrigues, independent of the module's Euler code
    K = np.zeros((200, 3, 3))
    K[:, [2, 0, 1], [1, 2, 0]] = axis
    K[:, [1, 2, 0], [2, 0, 1]] = -axis
    R = np.eye(3) + np.sin(angle)[:, None, None] * K + (1 - np.cos(angle))[:, None, None] * K @ K
    w = rotation_vector(R)
    np.testing.assert_allclose(w[3:], v[3:], atol=1e-9)
    np.testing.assert_allclose(w[:2], v[:2], atol=1e-9)
    assert np.isclose(np.linalg.norm(w[2]), np.pi) and abs(abs(w[2] @ axis[2]) - np.pi) < 1e-9


# -- root options --------------------------------------------------------------------------


@pytest.mark.parametrize("angles", ANGLES)
def test_heading_removal_ignores_a_constant_yaw(clip, angles):
    _, m, layout = clip
    R = bone_matrices(m.values, layout)["root"]
    yawed = _with_root(m.values, layout, euler_to_matrix([[73.0]], "y") @ R)
    rep = f"{angles}+heading"
    X0, _ = features(m.values, layout, rep, dtype=np.float64)
    X1, _ = features(yawed, layout, rep, dtype=np.float64)
    np.testing.assert_allclose(X1, X0, atol=1e-6)
    K0, _ = features(m.values, layout, f"{angles}+keep", dtype=np.float64)
    K1, _ = features(yawed, layout, f"{angles}+keep", dtype=np.float64)
    assert np.abs(K1 - K0).max() > 1e-2  # kept root does see the yaw
    n_root = {"rotmat": 9, "sincos": 6}.get(angles, 3)
    np.testing.assert_array_equal(X0[:, n_root:], K0[:, n_root:])  # the bones are untouched


def test_heading_keeps_tilt():
    rng = np.random.default_rng(2)
    n = 300
    theta = rng.uniform(-80, 80, n)
    phi = rng.uniform(0, 2 * np.pi, n)
    axis = np.stack([np.cos(phi), np.zeros(n), np.sin(phi)], axis=1)
    # A turn by theta about the horizontal axis: R_x(theta) seen from a frame whose x is it.
    frame = euler_to_matrix(np.degrees(-phi)[:, None], "y")
    tilt = frame @ euler_to_matrix(theta[:, None], "x") @ np.swapaxes(frame, 1, 2)
    np.testing.assert_allclose((tilt @ axis[..., None])[..., 0], axis, atol=1e-12)
    S, psi = remove_heading(tilt)
    np.testing.assert_allclose(S, tilt, atol=1e-12)
    np.testing.assert_allclose(psi, 0, atol=1e-9)
    yaw = rng.uniform(-180, 180, n)
    S2, psi2 = remove_heading(euler_to_matrix(yaw[:, None], "y") @ tilt)
    np.testing.assert_allclose(S2, tilt, atol=1e-12)
    np.testing.assert_allclose(wrap_degrees(psi2 - yaw), 0, atol=1e-9)


@pytest.mark.parametrize("angles", ANGLES)
def test_a_pure_tilt_root_is_unchanged_by_heading_removal(hdm, angles):
    _, m, layout = hdm
    n = len(m.values)
    t = np.linspace(0, 1, n)
    # Leaning by up to 30 degrees about a horizontal axis that sweeps round.
    frame = euler_to_matrix(-360 * t[:, None], "y")
    tilt = frame @ euler_to_matrix(30 * np.sin(5 * t)[:, None], "x") @ np.swapaxes(frame, 1, 2)
    frames = _with_root(m.values, layout, tilt)
    H, _ = features(frames, layout, f"{angles}+heading", dtype=np.float64)
    K, _ = features(frames, layout, f"{angles}+keep", dtype=np.float64)
    np.testing.assert_allclose(H, K, atol=1e-9)


def test_heading_on_real_root_is_a_horizontal_axis_tilt(clip):
    _, m, layout = clip
    X, _ = features(m.values, layout, "rotmat+heading", dtype=np.float64)
    S = X[:, :9].reshape(-1, 3, 3)
    w = rotation_vector(S)
    np.testing.assert_allclose(w[:, 1], 0, atol=1e-9)  # no turn about Y left
    # The tilt keeps the body's up vector's angle to the vertical.
    R = bone_matrices(m.values, layout)["root"]
    np.testing.assert_allclose(S[:, 1, 1], R[:, 1, 1], atol=1e-12)
    names = feature_names(layout, "branch+heading")
    assert list(names[:3]) == ["root.tilt.rx", "root.tilt.ry", "root.tilt.rz"]


def test_drop_has_no_root(clip):
    _, m, layout = clip
    for a in ANGLES:
        names = feature_names(layout, f"{a}+drop")
        assert not any(n.startswith("root") for n in names)
        X, parts = features(m.values, layout, f"{a}+drop")
        K, _ = features(m.values, layout, f"{a}+keep")
        assert X.shape[1] == len(names) == K.shape[1] - {"rotmat": 9, "sincos": 6}.get(a, 3)
        np.testing.assert_array_equal(X, K[:, K.shape[1] - X.shape[1] :])


# -- center, velocity ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "rep", ["raw+keep+center", "rotmat+heading+center", "sincos+keep+center+vel2"]
)
def test_center_gives_zero_column_means(clip, rep):
    _, m, layout = clip
    X, _ = features(m.values, layout, rep, dtype=np.float64)
    np.testing.assert_allclose(X.mean(axis=0), 0, atol=1e-9)
    X32, _ = features(m.values, layout, rep)
    assert np.abs(X32.mean(axis=0, dtype=np.float64)).max() < 1e-4


@pytest.mark.parametrize("rep", [r for r in ALL_REPS if r.velocity])
def test_velocity_of_a_constant_clip_is_zero(hdm, rep):
    _, m, layout = hdm
    still = np.repeat(m.values[40:41], 30, axis=0)
    X, parts = features(still, layout, rep)
    assert X.shape == (30, len(feature_names(layout, rep))) == (30, len(parts))
    np.testing.assert_allclose(X, 0, atol=1e-6)


@pytest.mark.parametrize("angles", ANGLES)
@pytest.mark.parametrize("about", ["body", "world"])
def test_root_angular_velocity_of_a_steady_turn_is_constant(hdm, angles, about):
    _, m, layout = hdm
    n, k, rate = 90, 4, 3.0  # degrees per frame
    R0 = bone_matrices(m.values[40:41], layout)["root"]
    turn = euler_to_matrix(rate * np.arange(n)[:, None], "y")
    R = R0 @ turn if about == "body" else turn @ R0
    frames = _with_root(np.repeat(m.values[40:41], n, axis=0), layout, R)
    X, _ = features(frames, layout, f"{angles}+keep+vel{k}", dtype=np.float64)
    w = X[:, :3]
    np.testing.assert_allclose(w, np.broadcast_to(w[0], w.shape), atol=1e-9)
    unit = 1.0 if angles in ("sincos", "rotmat") else 180 / np.pi
    expected = (np.array([0, 1, 0]) if about == "body" else R0[0].T @ [0, 1, 0]) * np.radians(
        rate * k
    )
    np.testing.assert_allclose(w[0], expected * unit, atol=1e-9)
    np.testing.assert_allclose(X[:, 3:], 0, atol=1e-9)  # bones did not move
    H, _ = features(frames, layout, f"{angles}+heading+vel{k}", dtype=np.float64)
    np.testing.assert_array_equal(H, X)


def test_velocity_is_a_k_frame_difference_edge_padded(hdm):
    _, m, layout = hdm
    k = 4
    P, _ = features(m.values, layout, "raw+drop", dtype=np.float64)
    V, _ = features(m.values, layout, f"raw+drop+vel{k}", dtype=np.float64)
    n = m.n_frames
    assert V.shape == P.shape
    np.testing.assert_allclose(V[: n - k], P[k:] - P[:-k], atol=1e-12)
    np.testing.assert_array_equal(V[n - k :], np.repeat(V[n - k - 1 : n - k], k, axis=0))
    W, _ = features(m.values, layout, f"branch+drop+vel{k}", dtype=np.float64)
    assert W.min() >= -180 and W.max() < 180
    short, _ = features(m.values[:3], layout, "rotmat+keep+vel4")
    assert short.shape == (3, 255) and not short.any()
    names = feature_names(layout, "rotmat+heading+vel4")
    assert list(names[:4]) == ["root.wx.d4", "root.wy.d4", "root.wz.d4", "lowerback.R00.d4"]


# -- Representation ------------------------------------------------------------------------


@pytest.mark.parametrize("rep", ALL_REPS, ids=str)
def test_representation_round_trip(rep):
    assert Representation.parse(str(rep)) == rep


def test_representation_parse_examples():
    assert Representation.parse("rotmat+heading+center") == Representation(
        "rotmat", "heading", True, 0
    )
    assert Representation.parse("rotmat+heading+vel4") == Representation(
        "rotmat", "heading", False, 4
    )
    assert str(Representation.parse("vel2+center+sincos")) == "sincos+center+vel2"
    assert str(Representation.parse("heading+rotmat")) == "rotmat+heading"
    assert str(Representation()) == "raw" == str(Representation.parse("raw+keep"))
    assert str(Representation.parse("keep")) == "raw"
    assert Representation.parse("branch").root == "keep"


@pytest.mark.parametrize(
    "name, match",
    [
        ("rotmat+headng", r"unknown token 'headng'; allowed: raw, wrapped, branch, sincos, rotmat"),
        ("rotmat+vel0", r"unknown token 'vel0'.*vel<k> with k >= 1"),
        ("raw+rotmat", r"token 'rotmat' repeats the angles already given by 'raw'"),
        ("raw+center+center", r"repeats the center"),
        ("", r"non-empty"),
        ("raw++keep", r"unknown token ''"),
    ],
)
def test_representation_parse_errors(name, match):
    with pytest.raises(ValueError, match=match):
        Representation.parse(name)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"angles": "quat"}, r"'angles' must be one of raw, wrapped.*\(got 'quat'\)"),
        ({"root": "yaw"}, r"'root' must be one of keep, drop, heading \(got 'yaw'\)"),
        ({"velocity": -1}, r"'velocity' must be an int >= 0 \(got -1\)"),
        ({"center": 1}, r"'center' must be a bool"),
    ],
)
def test_representation_field_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        Representation(**kw)


# -- SkeletonLayout ------------------------------------------------------------------------


def test_from_rows_equals_from_skeleton(con, clip):
    sk, m, layout = clip
    rows = skeleton_rows("s", sk, "0" * 64, m.bone_order)
    con.executemany(
        "INSERT INTO skeleton_dofs VALUES (?, ?, ?, ?, ?)",
        [[r["subject"], r["ordinal"], r["bone"], r["dof"], r["part"]] for r in rows["dofs"]],
    )
    con.executemany(
        "INSERT INTO skeleton_bones BY NAME SELECT ? AS subject, ? AS bone, ?::DOUBLE[3] AS "
        "direction, ? AS length, ?::DOUBLE[3] AS axis, ? AS axis_order, ?::VARCHAR[] AS dofs",
        [
            [
                b["subject"],
                b["bone"],
                b["direction"],
                b["length"],
                b["axis"],
                b["axis_order"],
                b["dofs"],
            ]
            for b in rows["bones"]
        ],
    )
    # Rows as DuckDB returns them, in an order that is not the frame order.
    dofs_rows = con.execute(
        "SELECT ordinal, bone, dof, part FROM skeleton_dofs ORDER BY dof, ordinal DESC"
    ).fetchall()
    bones_rows = con.execute(
        "SELECT bone, axis, axis_order, dofs FROM skeleton_bones ORDER BY bone DESC"
    ).fetchall()
    from_rows = SkeletonLayout.from_rows(dofs_rows, bones_rows, rows["skeletons"][0]["root_order"])
    assert from_rows == layout
    assert hash(from_rows) == hash(layout)
    np.testing.assert_array_equal(
        features(m.values, from_rows, "rotmat")[0], features(m.values, layout, "rotmat")[0]
    )


def test_from_rows_errors(clip):
    sk, m, layout = clip
    dofs_rows = [(i, b, d, p) for i, (b, d, p) in enumerate(layout.columns, 1)]
    bones_rows = [(b.name, b.axis, b.axis_order, list(b.dofs)) for b in sk.bones]
    with pytest.raises(ValueError, match="ordinals must be 1..n"):
        SkeletonLayout.from_rows(dofs_rows[1:], bones_rows, sk.root_order)
    with pytest.raises(ValueError, match="no row for bone 'lfemur'"):
        SkeletonLayout.from_rows(
            dofs_rows, [r for r in bones_rows if r[0] != "lfemur"], sk.root_order
        )
    bad = [(r[0], r[1], r[2], ["rz"]) if r[0] == "ltibia" else r for r in bones_rows]
    with pytest.raises(ValueError, match=r"bone 'ltibia': skeleton_bones lists dofs \['rz'\]"):
        SkeletonLayout.from_rows(dofs_rows, bad, sk.root_order)
    with pytest.raises(ValueError, match="do not follow 'root_order'"):
        SkeletonLayout.from_rows(dofs_rows, bones_rows, ("tx", "ty", "tz", "rz", "ry", "rx"))


def test_features_input_errors(hdm):
    _, m, layout = hdm
    with pytest.raises(
        ValueError, match=r"'frames' must have shape \(n, 62\) .*\(got \(10, 61\)\)"
    ):
        features(m.values[:10, :61], layout)
    bad = m.values[:10].copy()
    bad[3, 7] = np.nan
    with pytest.raises(ValueError, match="'frames' must be finite"):
        features(bad, layout)
    with pytest.raises(ValueError, match="unknown token 'quat'"):
        features(m.values, layout, "quat")


@pytest.mark.parametrize("rep", ALL_REPS, ids=str)
def test_every_representation_names_and_parts_its_columns(hdm, rep):
    _, m, layout = hdm
    X, parts = features(m.values[:20], layout, rep)
    names = feature_names(layout, rep)
    assert X.shape == (20, len(names)) == (20, len(parts)) and X.dtype == np.float32
    assert len(set(names)) == len(names)
    assert np.isfinite(X).all()
    assert set(parts) == {"torso", "rhand", "lhand", "rleg", "lleg"}


def test_features_each_equals_features_of_each_representation(clip):
    """Sharing the rotation matrices across representations changes no value."""
    from mocapdb.kernels.features import features_each

    _, m, layout = clip
    reps = [
        "rotmat+heading+center",
        "rotmat+heading+vel4",
        "raw",
        "sincos+heading+vel2",
        "rotmat+drop",
        "branch+heading",
    ]
    for rep, (X, parts) in zip(reps, features_each(m.values, layout, reps), strict=True):
        X1, parts1 = features(m.values, layout, rep)
        np.testing.assert_array_equal(X, X1)
        np.testing.assert_array_equal(parts, parts1)
