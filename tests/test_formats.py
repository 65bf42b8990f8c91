"""BVH beside ASF/AMC in the same tables, and the portable representation that lets a BVH
query find its AMC twin (the shared corpus holds 6 CMU trials in both formats)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner
from factories import write
from test_bvh import GOOD as TWO_JOINT_RIG  # Hips and Chest: no rig the portable features pose

import mocapdb
from mocapdb.cli import main
from mocapdb.ingest.bvh import read_bvh
from mocapdb.kernels.features import features
from mocapdb.kernels.fk import forward_kinematics, rig_from_bvh
from mocapdb.kernels.joints import CANONICAL_JOINTS
from mocapdb.kernels.portable import portable_features, to_y_up
from mocapdb.pipeline.codebooks import FitParams, fit_codebooks
from mocapdb.pipeline.encode import encode_clips
from mocapdb.pipeline.frames import Layouts, load_frames
from mocapdb.pipeline.ingest import ingest
from mocapdb.pipeline.search import read_query_file, similar

TWINS = ["02_01", "02_02", "07_03", "06_12", "06_14", "06_15"]


@pytest.fixture(scope="module")
def mixed_db(tmp_path_factory, data_dir):
    """The CMU AMC clips and the iClone BVH trials in one database, with a portable
    string codebook fitted on all of them and every clip encoded."""
    db = tmp_path_factory.mktemp("formats") / "mixed.duckdb"
    con = mocapdb.connect(db)
    report = ingest(con, [data_dir / "cmu", data_dir / "bvh"])
    assert report.ok, report.failed
    params = FitParams(representation="portable+center", parts=("full",), depth=12, subsample=4)
    fit_codebooks(con, "portable", params)
    encode_clips(con, "portable", histogram_levels=[1])
    con.close()
    return db


def test_bvh_files_are_clips_with_their_own_skeletons(mixed_db, data_dir):
    con = mocapdb.connect(mixed_db, read_only=True)
    rows = con.execute(
        "SELECT format, count(*), count(DISTINCT subject), min(fps), max(fps), sum(n_frames) "
        "FROM clips GROUP BY format ORDER BY format"
    ).fetchall()
    assert rows[0][:2] == ("amc", 105)
    # 40 trials; two distinct hierarchies (37 rooted at CC_Base_Hip, 3 at RL_BoneRoot).
    assert rows[1] == ("bvh", 40, 2, 60.0, 60.0, 17_076)
    skel = con.execute("SELECT format, count(*) FROM skeletons GROUP BY 1 ORDER BY 1").fetchall()
    assert skel[1] == ("bvh", 2) and skel[0][0] == "asf"
    # A twin is two clips: the AMC under its stem, the BVH under its file name.
    both = con.execute(
        "SELECT count(*) FROM clips WHERE clip_id IN ('02_01', '02_01.bvh')"
    ).fetchall()
    assert both == [(2,)]
    # Joints keep their verbatim names, offsets and channel listing; End Sites are kept.
    bone = con.execute(
        "SELECT channels, len(dofs), end_site FROM skeleton_bones b JOIN skeletons s "
        "USING (subject) WHERE s.name = 'CC_Base_Hip' AND b.bone = 'CC_Base_Hip'"
    ).fetchall()
    assert bone == [
        (["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"], 6, False)
    ]
    assert con.execute("SELECT count(*) FROM skeleton_bones WHERE end_site").fetchall()[0][0] > 0
    con.close()
    again = mocapdb.connect(mixed_db)
    r = ingest(again, [data_dir / "bvh"])
    assert r.unchanged and not r.ingested and not r.replaced
    again.close()


def test_stored_bvh_poses_pose_the_file_exactly(mixed_db, data_dir):
    """Stored rotations are reordered to apply first-listed-last (the AMC convention); the
    layout's rig reads them back in file order: the same joint positions as the file's."""
    con = mocapdb.connect(mixed_db, read_only=True)
    frames = load_frames(con, ["07_03.bvh"])["07_03.bvh"]
    subject = con.execute("SELECT subject FROM clips WHERE clip_id = '07_03.bvh'").fetchall()[0][0]
    layout = Layouts(con)[subject]
    con.close()
    skeleton, motion = read_bvh(data_dir / "bvh" / "cmu-iclone" / "07_03.bvh")
    want, _ = forward_kinematics(rig_from_bvh(skeleton), motion.values)
    got, _ = forward_kinematics(layout.rig, frames[:, layout.rig_columns])
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert layout.up == ("y", 1)


def test_portable_features_ignore_where_the_body_is_facing_and_its_size():
    rng = np.random.default_rng(0)
    P = rng.normal(size=(6, len(CANONICAL_JOINTS), 3))
    joint_map = {j: i for i, j in enumerate(CANONICAL_JOINTS)}
    X, parts = portable_features(P, joint_map)
    th = 0.9
    R = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    moved, _ = portable_features(2.54 * (P @ R.T) + [5.0, 0.0, -3.0], joint_map)
    np.testing.assert_allclose(moved, X, atol=1e-5)
    z_up, _ = portable_features(P @ to_y_up(("z", 1)), joint_map, ("z", 1))
    np.testing.assert_allclose(z_up, X, atol=1e-5)
    assert X.shape == (6, 55) and set(parts) == {"torso", "rhand", "lhand", "rleg", "lleg"}
    assert portable_features(P, joint_map, velocity=2)[0].shape == (6, 59)
    with pytest.raises(ValueError, match="needs joint"):
        portable_features(P, {"pelvis": 0})


def test_a_twin_in_two_formats_has_near_portable_poses(mixed_db):
    """The same trial as AMC (CMU skeleton, Y-up, inches) and as iClone BVH (Character
    Creator rig, cm): portable poses nearer each other than to any other clip's."""
    con = mocapdb.connect(mixed_db, read_only=True)
    layouts = Layouts(con)
    subjects = dict(con.execute("SELECT clip_id, subject FROM clips").fetchall())
    fps = dict(con.execute("SELECT clip_id, fps FROM clips").fetchall())
    ids = ["07_03", "07_03.bvh", "02_01"]
    frames = load_frames(con, ids)

    def mean_pose(clip):
        X, _ = features(frames[clip], layouts[subjects[clip]], "portable")
        step = int(round(fps[clip] / 30))
        return X[::step].mean(axis=0)

    amc, bvh, other = (mean_pose(c) for c in ids)
    con.close()
    assert np.linalg.norm(amc - bvh) < np.linalg.norm(other - bvh)


def test_a_bvh_query_finds_its_amc_twin(mixed_db):
    con = mocapdb.connect(mixed_db, read_only=True)
    ranks = []
    for twin in TWINS:
        hits = similar(con, f"{twin}.bvh", k=200, level=12, codebook_id="portable")
        amc = [h.clip_id for h in hits if not h.clip_id.endswith(".bvh")]
        ranks.append(amc.index(twin) + 1)
    con.close()
    # Measured 1, 1, 2, 1, 1, 1 (bench/formats.py has every level).
    assert np.median(ranks) == 1 and max(ranks) <= 3, ranks


def test_a_bvh_file_outside_the_corpus_as_a_query(mixed_db, data_dir):
    path = data_dir / "bvh" / "cmu-iclone" / "02_01.bvh"
    values, layout, _ = read_query_file(path)
    assert values.shape[1] == len(layout.columns) and layout.rig is not None
    r = CliRunner().invoke(
        main,
        [
            "similar",
            str(path),
            "--db",
            str(mixed_db),
            "--codebook",
            "portable",
            "-k",
            "3",
            "--json",
        ],
    )
    assert r.exit_code == 0, r.output
    rows = json.loads(r.output)
    assert [set(row) for row in rows] == [{"rank", "clip_id", "srp", "mlm", "l", "t"}] * 3
    assert "02_01" in [row["clip_id"] for row in rows]


def test_query_and_subclip_speak_json(mixed_db):
    r = CliRunner().invoke(
        main,
        [
            "query",
            "--db",
            str(mixed_db),
            "--json",
            "SELECT format, count(*) AS n FROM clips GROUP BY 1 ORDER BY 1",
        ],
    )
    assert r.exit_code == 0 and json.loads(r.output) == [
        {"format": "amc", "n": 105},
        {"format": "bvh", "n": 40},
    ]


def test_export_amc_to_bvh_keeps_every_joint_position(mixed_db, data_dir, tmp_path):
    """The round trip through the BVH reader reproduces the ASF skeleton's joint positions
    (BVH joint b is where ASF bone b starts) within 1e-4 of the skeleton's size."""
    from mocapdb.ingest.amc import read_amc
    from mocapdb.ingest.asf import read_asf
    from mocapdb.kernels.fk import rig_from_asf

    out = tmp_path / "07_03.bvh"
    r = CliRunner().invoke(
        main, ["export", "07_03", "--db", str(mixed_db), "--format", "bvh", "--out", str(out)]
    )
    assert r.exit_code == 0, r.output
    skeleton, motion = read_bvh(out)
    got, _ = forward_kinematics(rig_from_bvh(skeleton), motion.values)
    asf = read_asf(data_dir / "cmu" / "asf" / "07.asf")
    amc = read_amc(data_dir / "cmu" / "amc" / "07_03.amc", asf)
    rig = rig_from_asf(asf, amc.bone_order)
    want, _ = forward_kinematics(rig, amc.values)
    parent = {b.name: b.parent or "root" for b in asf.bones}
    names = rig_from_bvh(skeleton).joints
    size = np.ptp(want.reshape(-1, 3), axis=0).max()
    for j, name in enumerate(names):
        if name in parent:
            err = np.abs(got[:, j] - want[:, rig.index(parent[name])]).max()
            assert err < 1e-4 * size, (name, err)
    assert motion.n_frames == amc.n_frames and motion.fps == pytest.approx(120.0)


def test_export_a_bvh_clip_and_an_amc_clip_as_they_were(mixed_db, data_dir, tmp_path):
    from mocapdb.ingest.amc import read_amc
    from mocapdb.ingest.asf import read_asf

    runner = CliRunner()
    bvh_out, amc_out = tmp_path / "b.bvh", tmp_path / "a.amc"
    args = ["--db", str(mixed_db), "--out"]
    assert (
        runner.invoke(
            main, ["export", "02_02.bvh", "--format", "bvh", *args, str(bvh_out)]
        ).exit_code
        == 0
    )
    assert (
        runner.invoke(main, ["export", "02_02", "--format", "amc", *args, str(amc_out)]).exit_code
        == 0
    )
    (sk0, m0), (sk1, m1) = (
        read_bvh(data_dir / "bvh" / "cmu-iclone" / "02_02.bvh"),
        read_bvh(bvh_out),
    )
    assert sk1.content_hash() == sk0.content_hash()
    np.testing.assert_allclose(m1.values, m0.values, atol=1e-6)
    asf = read_asf(data_dir / "cmu" / "asf" / "02.asf")
    original = read_amc(data_dir / "cmu" / "amc" / "02_02.amc", asf)
    again = read_amc(amc_out, asf)
    np.testing.assert_allclose(again.values, original.values, atol=1e-6)
    r = runner.invoke(main, ["export", "02_02.bvh", "--format", "amc", *args, str(amc_out)])
    assert r.exit_code == 1 and "AMC export needs an ASF skeleton" in r.stderr


def test_a_portable_model_labels_clips_of_any_rig(mixed_db, data_dir):
    """Trained on the CMU AMC clips' portable features, a model labels the BVH trials too
    (a per-bone model is not asked to: the job skips them), and ranks by a BVH file."""
    db = str(mixed_db)
    runner = CliRunner()
    r = runner.invoke(
        main,
        [
            "labels",
            "import",
            str(data_dir / "cmu" / "labels.csv"),
            "--db",
            db,
            "--label-column",
            "category",
            "--source",
            "cmu",
        ],
    )
    assert r.exit_code == 0, r.output
    r = runner.invoke(
        main,
        [
            "train",
            "--db",
            db,
            "--model",
            "any",
            "--labels-source",
            "cmu",
            "--representation",
            "portable",
        ],
    )
    assert r.exit_code == 0, r.output
    r = runner.invoke(main, ["label", "--db", db, "--model", "any", "--corpus", "cmu-iclone"])
    assert r.exit_code == 0 and "labelled 40 clips" in r.output, r.output
    path = data_dir / "bvh" / "cmu-iclone" / "06_12.bvh"
    r = runner.invoke(
        main, ["similar", str(path), "--db", db, "--model", "any", "-k", "5", "--json"]
    )
    assert r.exit_code == 0, r.output
    assert len(json.loads(r.output)) == 5
    con = mocapdb.connect(mixed_db, read_only=True)
    reps = con.execute("SELECT representations FROM models WHERE model = 'any'").fetchall()
    con.close()
    assert reps == [(["portable+center", "portable+vel4"],)]
    r = runner.invoke(
        main,
        [
            "train",
            "--db",
            db,
            "--model",
            "x",
            "--labels-source",
            "cmu",
            "--representation",
            "bogus",
        ],
    )
    assert r.exit_code == 1 and "unknown token 'bogus'" in r.stderr


def test_a_query_file_has_the_layout_key_of_its_stored_clip(mixed_db):
    """Read as a query (not ingested), an AMC or BVH file's skeleton gets the pose-layout key
    its stored clip has in clip_layouts: both rigs of the BVH trials and the ASF skeletons."""
    con = mocapdb.connect(mixed_db, read_only=True)
    try:
        stored = dict(con.q.job.clip_layouts())
        # One clip of every skeleton (2 BVH hierarchies, the CMU subjects' ASF files).
        rows = con.execute(
            "SELECT min(clip_id), min(source_path) FROM clips GROUP BY subject"
        ).fetchall()
    finally:
        con.close()
    assert len({stored[c] for c, _ in rows}) >= 3
    for clip_id, path in rows:
        assert read_query_file(path).layout_key == stored[clip_id], path


def test_a_file_of_another_rig_is_refused_by_a_per_bone_codebook(mixed_db, data_dir, tmp_path):
    """A motion string of a BVH trial of another rig from a codebook fitted on the AMC clips'
    per-bone angles would mean nothing: refused, naming the file; an AMC file is encoded, and
    the portable codebook (fitted on both rigs) reads the BVH trial."""
    from conftest import copy_db

    from mocapdb.errors import ModelError
    from mocapdb.pipeline.search import string_of_file

    con = mocapdb.connect(copy_db(mixed_db, tmp_path))
    try:
        amc = [
            c for (c,) in con.execute("SELECT clip_id FROM clips WHERE format = 'amc'").fetchall()
        ]
        params = FitParams(representation="rotmat", parts=("full",), depth=6, subsample=8)
        fit_codebooks(con, "bones", params, clip_ids=amc)
        bvh = data_dir / "bvh" / "cmu-iclone" / "06_12.bvh"
        with pytest.raises(
            ModelError, match=r"06_12\.bvh: codebook 'bones' was trained on other skeletons"
        ):
            string_of_file(con, "bones", 6, bvh)
        assert len(string_of_file(con, "bones", 6, data_dir / "cmu" / "amc" / "02_01.amc"))
        assert len(string_of_file(con, "portable", 6, bvh))
    finally:
        con.close()


def test_clips_a_model_or_codebook_cannot_read_are_skipped_by_name(mixed_db, data_dir, tmp_path):
    """A two-joint BVH rig ingests, but the portable features cannot pose it: labelling with
    a portable model failed for every clip of the batch ("the portable representation needs
    joint(s) spine, ..."), and so did every later job; encoding every clip with a per-bone
    codebook failed on the first BVH trial ("'X' must have 261 columns"). Such clips are
    left out and named; the others are labelled and encoded."""
    from conftest import copy_db

    from mocapdb.pipeline.label import label_clips
    from mocapdb.pipeline.label_sets import import_labels
    from mocapdb.pipeline.train import clips_of_other_rigs, train_model

    tiny = write(tmp_path / "rigs" / "tiny.bvh", TWO_JOINT_RIG)
    con = mocapdb.connect(copy_db(mixed_db, tmp_path))
    try:
        assert ingest(con, [tiny]).ok
        import_labels(con, data_dir / "cmu" / "labels.csv", label_column="category", source="cmu")
        train_model(con, "any", labels_source="cmu", representation="portable")
        assert clips_of_other_rigs(con, "any") == ["tiny.bvh"]
        r = label_clips(con, "any", ["02_01", "tiny.bvh", "02_01.bvh"])
        assert r.n_clips == 2 and r.skipped == ["tiny.bvh"]
        assert "1 clips (tiny.bvh): their skeletons lack joints" in r.skipped_note
        rows = con.execute("SELECT clip_id FROM predictions WHERE model = 'any' ORDER BY 1")
        assert rows.fetchall() == [("02_01",), ("02_01.bvh",)]
        amc = [
            c for (c,) in con.execute("SELECT clip_id FROM clips WHERE format = 'amc'").fetchall()
        ]
        params = FitParams(representation="rotmat", parts=("full",), depth=6, subsample=8)
        fit_codebooks(con, "bones", params, clip_ids=amc)
        report = encode_clips(con, "bones", string_levels=[6], histogram_levels=[1])
        assert report.clips == len(amc)
        assert "41 clips (01_01.bvh, 01_08.bvh, 01_14.bvh and 38 more): they are of " in (
            report.summary()
        )
        # A BVH clip's id ends in .bvh: it was taken for a missing file ("cannot read").
        with pytest.raises(mocapdb.MocapdbError, match="clip '02_01.bvh' has no motion string"):
            similar(con, "02_01.bvh", codebook_id="bones", level=6)
    finally:
        con.close()


def test_a_per_bone_model_refuses_to_segment_clips_of_another_rig(mixed_db, data_dir, tmp_path):
    """Segmenting a BVH trial with a model trained on the AMC clips' per-bone features is a
    clear error naming the clip (it was an IndexError deep in the scorer); a portable model
    sees no clip of another rig."""
    from conftest import copy_db

    from mocapdb.errors import ModelError
    from mocapdb.pipeline.label_sets import import_labels
    from mocapdb.pipeline.segment import segment_clips
    from mocapdb.pipeline.train import clips_of_other_rigs, train_model

    con = mocapdb.connect(copy_db(mixed_db, tmp_path))
    try:
        import_labels(con, data_dir / "cmu" / "labels.csv", label_column="category", source="cmu")
        train_model(con, "bones", labels_source="cmu")
        with pytest.raises(
            ModelError,
            match=r"'bones' cannot segment 1 clips \(06_12\.bvh\): they are of skeletons",
        ):
            segment_clips(con, "bones", ["06_12.bvh"])
        assert "06_12.bvh" in clips_of_other_rigs(con, "bones")
        assert "06_12" not in clips_of_other_rigs(con, "bones")
        train_model(con, "any", labels_source="cmu", representation="portable")
        assert clips_of_other_rigs(con, "any") == []
    finally:
        con.close()
