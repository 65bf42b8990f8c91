"""The viewer's JSON API on a small real-data database, through Starlette's TestClient:
every endpoint, the corpus list's filters, sort and paging, bad input answered 4xx JSON,
503 while another process writes, and nothing written by any request.

``build_viewer_db`` is shared with the browser and export tests: eight real clips (HDM05,
CMU, two CMU clips over 10 s), a small real codebook with motion strings, neighbours and a
sub-clip index, and hand-made predictions, scores, labels, segments and clip vectors.
"""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import mocapdb
from mocapdb.ingest.amc import read_amc
from mocapdb.ingest.asf import read_asf
from mocapdb.kernels.fk import forward_kinematics, rig_from_asf
from mocapdb.pipeline.codebooks import FitParams, fit_codebooks
from mocapdb.pipeline.encode import encode_clips
from mocapdb.pipeline.ingest import ingest
from mocapdb.pipeline.search import build_index, find_subclips, refresh_neighbors
from mocapdb.viewer.app import ServeOptions, create_app

with warnings.catch_warnings():  # Starlette 1.x prefers httpx2; httpx still works
    warnings.simplefilter("ignore")
    from starlette.testclient import TestClient

CLIPS = {
    "hdm05": [
        "HDM_bd_squat1Reps_001_120",
        "HDM_bd_squat1Reps_002_120",
        "HDM_bd_jogLeftCircle4StepsRstart_001_120",
        "HDM_bd_kickLFront1Reps_001_120",
        "HDM_mm_squat1Reps_037_120",
    ],
    "cmu": ["09_06"],
    "cmu/extra": ["131_05", "131_02"],
}
BVH = "07_12.bvh"  # an iClone export: 141 joints, Z up, centimetres, 60 fps
LONG = "131_05"  # 1264 frames at 120 fps: the "10 s clip"
LEVEL = 6
# label, confidence of the newest model, per clip; 09_06 has no prediction.
PREDICTED = {
    "HDM_bd_squat1Reps_001_120": ("squat1Reps", 0.91),
    "HDM_bd_squat1Reps_002_120": ("squat1Reps", 0.84),
    "HDM_mm_squat1Reps_037_120": ("squat1Reps", 0.42),
    "HDM_bd_jogLeftCircle4StepsRstart_001_120": ("jogLeftCircle4StepsRstart", 0.77),
    "HDM_bd_kickLFront1Reps_001_120": ("unknown", 0.30),
    "131_05": ("jogLeftCircle4StepsRstart", 0.55),
    "131_02": ("kickLFront1Reps", 0.66),
}
SEGMENTS = [(1, 400, "jogLeftCircle4StepsRstart", 0.7), (401, 900, "hopBothLegs1hops", 0.6),
            (901, 1264, "squat1Reps", 0.8)]  # fmt: skip


def build_viewer_db(folder: Path, data_dir: Path) -> Path:
    """The small database every viewer test reads (about 1.5 s to build): eight AMC clips
    and one BVH clip."""
    src = folder / "data"
    for sub, ids in CLIPS.items():
        (src / sub / "amc").mkdir(parents=True, exist_ok=True)
        for clip_id in ids:
            shutil.copy(data_dir / sub / "amc" / f"{clip_id}.amc", src / sub / "amc")
        shutil.copytree(data_dir / sub / "asf", src / sub / "asf", dirs_exist_ok=True)
    (src / "bvh").mkdir()
    shutil.copy(data_dir / "bvh" / "cmu-iclone" / BVH, src / "bvh")
    path = folder / "viewer.duckdb"
    db = mocapdb.connect(path)
    try:
        report = ingest(db, [src])
        assert report.ok and len(report.ingested) == 9, report.failed
        params = FitParams(
            representation="rotmat+heading+center", parts=("full",), depth=8, n_iter=5
        )
        amc = [c for ids in CLIPS.values() for c in ids]  # the BVH rig is another layout
        fit_codebooks(db, "cb", params, clip_ids=amc)
        encode_clips(db, "cb", amc)
        refresh_neighbors(db, "cb", level=LEVEL, k=3)
        build_index(db, "cb", level=LEVEL)
        _insert_model_rows(db)
    finally:
        db.close()
    return path


def _insert_model_rows(db) -> None:
    for model, when in (("old", "2024-01-01"), ("new", "2025-01-01")):
        db.execute(
            "INSERT INTO models (model, method, labels_source, representations, codebook_ids,"
            " classes, training_clips, params, artifact_file, artifact_sha256, fit_seconds,"
            " created_at) VALUES (?, 'improved', NULL, [], [], [], [], '{}', 'x', 'x', 0, ?)",
            [model, when],
        )
    for clip_id, (label, conf) in PREDICTED.items():
        db.execute(
            "INSERT INTO predictions (clip_id, model, label, confidence, predicted_at)"
            " VALUES (?, 'new', ?, ?, now()::TIMESTAMP)",
            [clip_id, label, conf],
        )
    db.execute(
        "INSERT INTO predictions (clip_id, model, label, confidence, predicted_at)"
        " VALUES ('09_06', 'old', 'walk', 0.5, now()::TIMESTAMP)"
    )
    for label, score in (("squat1Reps", 0.6), ("jogLeftCircle4StepsRstart", 0.3)):
        db.execute(
            "INSERT INTO scores (clip_id, model, method, label, score)"
            " VALUES ('HDM_bd_squat1Reps_001_120', 'new', 'improved', ?, ?)",
            [label, score],
        )
    db.execute(
        "INSERT INTO labels (clip_id, label, source) SELECT clip_id, 'squat1Reps', 'hdm05' FROM clips "
        "WHERE clip_id LIKE '%squat%'"
    )
    for first, last, label, score in SEGMENTS:
        db.execute(
            "INSERT INTO segments (clip_id, first_frame, last_frame, label, score, model)"
            " VALUES ('131_05', ?, ?, ?, ?, 'new')",
            [first, last, label, score],
        )
    rng = np.random.default_rng(0)
    for clip_id in sorted(PREDICTED):
        v = np.abs(rng.normal(size=16))
        db.execute(
            "INSERT INTO clip_vectors (clip_id, model, vector) VALUES (?, 'new', ?)",
            [clip_id, (v / np.linalg.norm(v)).tolist()],
        )


def file_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def viewer_db(tmp_path_factory, data_dir) -> Path:
    return build_viewer_db(tmp_path_factory.mktemp("viewer"), data_dir)


@pytest.fixture(scope="module")
def client(viewer_db):
    with TestClient(create_app(viewer_db)) as c:
        yield c


def ids(body) -> list[str]:
    return [r["clip_id"] for r in body["rows"]]


def ok(client, url) -> dict:
    r = client.get(url)
    assert r.status_code == 200, (url, r.text)
    assert r.headers["content-type"].startswith("application/json")
    return r.json()


# -- the corpus list ----------------------------------------------------------------------


def test_clip_list_uses_the_newest_model_with_predictions(client):
    body = ok(client, "/api/clips")
    assert body["model"] == "new" and body["total"] == 9 and body["offset"] == 0
    assert ids(body) == sorted(ids(body)) and len(ids(body)) == 9
    row = next(r for r in body["rows"] if r["clip_id"] == LONG)
    assert row == {
        "clip_id": LONG,
        "corpus": "extra",
        "subject": "131",
        "fps": 120.0,
        "n_frames": 1264,
        "duration": pytest.approx(1264 / 120),
        "label": "jogLeftCircle4StepsRstart",
        "confidence": 0.55,
    }
    assert next(r for r in body["rows"] if r["clip_id"] == "09_06")["label"] is None


@pytest.mark.parametrize(
    "query, expected",
    [
        ("label=squat1Reps", [c for c, (lab, _) in PREDICTED.items() if lab == "squat1Reps"]),
        ("subject=131", ["131_02", "131_05"]),
        ("corpus=cmu", ["09_06"]),
        ("unknown=1", ["09_06", BVH, "HDM_bd_kickLFront1Reps_001_120"]),
        ("low=1", [c for c, (_, conf) in PREDICTED.items() if conf < 0.5]),
        ("below=0.7", [c for c, (_, conf) in PREDICTED.items() if conf < 0.7]),
        ("low=1&below=0.35", ["HDM_bd_kickLFront1Reps_001_120"]),
        ("q=SQUAT&subject=bd", ["HDM_bd_squat1Reps_001_120", "HDM_bd_squat1Reps_002_120"]),
        ("model=old&label=walk", ["09_06"]),
        ("label=nothing", []),
    ],
)
def test_clip_list_filters(client, query, expected):
    body = ok(client, f"/api/clips?{query}")
    assert ids(body) == sorted(expected)
    assert body["total"] == len(expected)


def test_clip_list_sorts_with_missing_values_last(client):
    def nones_last_then(values, reverse=False):
        known = [v for v in values if v is not None]
        return values == sorted(known, reverse=reverse) + [None] * (len(values) - len(known))

    body = ok(client, "/api/clips?sort=confidence&order=desc")
    assert nones_last_then([r["confidence"] for r in body["rows"]], reverse=True)
    asc = ok(client, "/api/clips?sort=confidence")["rows"]
    assert nones_last_then([r["confidence"] for r in asc])
    frames = [r["n_frames"] for r in ok(client, "/api/clips?sort=duration&order=desc")["rows"]]
    durations = [r["duration"] for r in ok(client, "/api/clips?sort=duration&order=desc")["rows"]]
    assert durations == sorted(durations, reverse=True) and len(frames) == 9
    labels = [r["label"] for r in ok(client, "/api/clips?sort=label")["rows"]]
    assert nones_last_then(labels)


def test_clip_list_pages_cover_every_clip_once(client):
    seen = []
    for offset in (0, 4, 8):
        body = ok(client, f"/api/clips?limit=4&offset={offset}&sort=n_frames")
        assert body["total"] == 9 and body["limit"] == 4
        seen += ids(body)
    assert len(seen) == len(set(seen)) == 9
    past = ok(client, "/api/clips?limit=3&offset=50&label=squat1Reps")
    assert past["rows"] == [] and past["total"] == 3


def test_facets_offer_models_labels_subjects_corpora(client):
    body = ok(client, "/api/facets")
    assert body["model"] == "new"
    assert [m["model"] for m in body["models"]] == ["new", "old"]
    assert body["labels"] == sorted({lab for lab, _ in PREDICTED.values()})
    assert body["subjects"][:4] == ["09", "131", "bd", "bvh-d56d7c63d7fc"]
    assert body["corpora"] == ["bvh", "cmu", "extra", "hdm05"]


# -- one clip -------------------------------------------------------------------------------


def test_clip_detail(client):
    body = ok(client, "/api/clips/HDM_bd_squat1Reps_001_120")
    assert body["label"] == "squat1Reps" and body["confidence"] == 0.91
    assert body["model"] == "new" and body["n_frames"] == 140 and body["fps"] == 120.0
    assert body["scores"][0] == {"label": "squat1Reps", "score": 0.6}
    assert body["labels"] == [{"source": "hdm05", "label": "squat1Reps"}]
    assert ok(client, "/api/clips/131_05")["segment_models"] == ["new"]
    assert ok(client, "/api/clips/09_06")["label"] is None
    assert ok(client, "/api/clips/09_06?model=old")["label"] == "walk"


def test_poses_match_forward_kinematics_of_the_source_files(client, data_dir):
    body = ok(client, "/api/clips/09_06/poses")
    n, J = body["frames"], len(body["joints"])
    assert (body["first"], body["last"], body["step"], n) == (1, 141, 1, 141)
    assert body["joints"][0] == "root" and body["parents"][0] == -1 and body["units"] == "m"
    pos = np.array(body["positions"]).reshape(n, J, 3)
    skeleton = read_asf(data_dir / "cmu" / "asf" / "09.asf")
    motion = read_amc(data_dir / "cmu" / "amc" / "09_06.amc", skeleton)
    rig = rig_from_asf(skeleton, motion.bone_order)
    want, _ = forward_kinematics(rig, motion.values)
    want *= 0.0254 / 0.45  # Acclaim: inches / length unit
    for j, name in enumerate(body["joints"]):
        np.testing.assert_allclose(pos[:, j], want[:, rig.index(name)], atol=2e-4)
    height = pos[0, :, 1].max() - pos[0, :, 1].min()
    assert 1.3 < height < 2.1  # a person, in metres


def test_bvh_poses_are_metres_with_y_up(client):
    body = ok(client, f"/api/clips/{BVH}/poses?rate=30")
    assert body["units"] == "m" and body["units_guessed"] is True  # BVH declares no unit
    assert body["fps"] == 60.0 and body["step"] == 2 and body["joints"][0] == "CC_Base_Hip"
    pos = np.array(body["positions"]).reshape(body["frames"], len(body["joints"]), 3)
    head, foot = body["joints"].index("CC_Base_Head"), body["joints"].index("CC_Base_L_Foot")
    assert (pos[:, head, 1] > pos[:, foot, 1] + 1.0).all()  # Z up in the file, Y up here
    assert 1.4 < np.ptp(pos[10, :, 1]) < 2.0  # centimetres, guessed from the height
    amc = ok(client, "/api/clips/09_06/poses")
    assert amc["units_guessed"] is False


@pytest.mark.parametrize(
    "query, first, last, step, frames",
    [
        ("first=10&last=20", 10, 20, 1, 11),
        ("step=4", 1, 141, 4, 36),
        ("rate=30", 1, 141, 4, 36),
        ("rate=60&anchor=8", 2, 141, 2, 70),
        ("first=141", 141, 141, 1, 1),
        # A rate slower than one frame per clip: its first frame, the step no longer than
        # the clip (not 12,000, past the limit on 'step' itself).
        ("rate=0.01", 1, 141, 141, 1),
        ("rate=0.01&anchor=100", 100, 141, 141, 1),
    ],
)
def test_poses_ranges_and_decimation(client, query, first, last, step, frames):
    body = ok(client, f"/api/clips/09_06/poses?{query}")
    assert (body["first"], body["last"], body["step"], body["frames"]) == (
        first,
        last,
        step,
        frames,
    )
    assert len(body["positions"]) == frames * len(body["joints"]) * 3
    full = np.array(ok(client, "/api/clips/09_06/poses")["positions"]).reshape(141, -1)
    part = np.array(body["positions"]).reshape(frames, -1)
    np.testing.assert_array_equal(part, full[first - 1 : last : step])


def test_segments(client):
    body = ok(client, f"/api/clips/{LONG}/segments")
    assert body["model"] == "new" and body["models"] == ["new"]
    assert [
        (s["first_frame"], s["last_frame"], s["label"], s["score"]) for s in body["segments"]
    ] == SEGMENTS
    none = ok(client, "/api/clips/09_06/segments")
    assert none["segments"] == [] and none["model"] is None


def test_similar_by_vectors_and_by_neighbours(client):
    body = ok(client, f"/api/clips/{LONG}/similar?k=3")
    assert body["by"] == "vectors" and body["model"] == "new" and len(body["rows"]) == 3
    assert LONG not in ids(body) and [r["rank"] for r in body["rows"]] == [1, 2, 3]
    scores = [r["score"] for r in body["rows"]]
    assert scores == sorted(scores, reverse=True) and all(0 < s <= 1 for s in scores)
    assert {"label", "fps", "n_frames", "subject"} <= set(body["rows"][0])
    nb = ok(client, f"/api/clips/{LONG}/similar?by=neighbors&k=2")
    assert nb["by"] == "neighbors" and nb["codebook_id"] == "cb" and nb["level"] == LEVEL
    assert len(nb["rows"]) == 2 and LONG not in ids(nb)
    # 09_06 has no clip vector: auto falls back to the neighbours.
    assert ok(client, "/api/clips/09_06/similar")["by"] == "neighbors"


def test_motion_string(client):
    body = ok(client, f"/api/clips/{LONG}/string")
    assert (
        body["codebook_id"] == "cb" and body["level"] == 8 and body["levels"] == list(range(1, 9))
    )
    assert len(body["symbols"]) == len(body["run_starts"]) == len(body["run_lengths"])
    assert body["run_starts"][0] == 1 and sum(body["run_lengths"]) == 1264
    assert all(0 <= s < 2**8 for s in body["symbols"])
    assert ok(client, f"/api/clips/{LONG}/string?level=3")["level"] == 3


def test_subclip_matches_the_pipeline_search(client, viewer_db):
    body = ok(client, f"/api/subclip?clip={LONG}&first=300&last=700&k=5&min_length=2")
    assert (body["clip"], body["first"], body["last"]) == (LONG, 300, 700)
    assert body["codebook_id"] == "cb" and body["level"] == LEVEL
    with mocapdb.connect(viewer_db, read_only=True) as db:
        want = find_subclips(
            db, LONG, frames=(300, 700), level=LEVEL, codebook_id="cb", limit=5, min_length=2
        )
    got = [(r["clip_id"], r["first_frame"], r["last_frame"], r["length"]) for r in body["rows"]]
    assert got == [(h.clip_id, h.first_frame, h.last_frame, h.length) for h in want]
    assert got and all(c != LONG for c, *_ in got)
    assert body["rows"][0]["label"] == PREDICTED.get(got[0][0], (None,))[0]


# -- what a client gets wrong ----------------------------------------------------------------


@pytest.mark.parametrize(
    "url, status, message",
    [
        ("/api/clips?limit=0", 400, r"'limit' must be an integer in 1\.\.500 \(got '0'\)"),
        ("/api/clips?limit=ten", 400, "'limit' must be an integer"),
        ("/api/clips?offset=-1", 400, "'offset' must be an integer"),
        ("/api/clips?sort=sha256", 400, "'sort' must be one of clip_id"),
        ("/api/clips?order=up", 400, "'order' must be one of asc, desc"),
        ("/api/clips?below=nan", 400, "'below' must be a number in 0..1"),
        ("/api/clips?unknown=maybe", 400, "'unknown' must be true or false"),
        ("/api/clips?sort=label;DROP TABLE clips", 400, "'sort' must be one of"),
        ("/api/clips?colour=red", 400, "unknown parameter 'colour'"),
        ("/api/clips?model=nope", 404, "model 'nope' has no predictions"),
        ("/api/clips/nope", 404, "no clip 'nope'"),
        ("/api/clips/nope/poses", 404, "no clip 'nope'"),
        ("/api/clips/09_06/poses?first=0", 400, "'first' must be an integer in 1"),
        ("/api/clips/09_06/poses?first=20&last=10", 400, "1 <= first <= last <= 141"),
        ("/api/clips/09_06/poses?last=142", 400, "1 <= first <= last <= 141"),
        ("/api/clips/09_06/poses?step=2&rate=30", 400, "give 'step' or 'rate', not both"),
        ("/api/clips/09_06/poses?anchor=500", 400, r"'anchor' must be a frame in 1\.\.141"),
        ("/api/clips/09_06/poses?step=x", 400, "'step' must be an integer"),
        # Only ASCII digits are numbers; a parameter given twice has no one meaning.
        ("/api/clips/09_06/poses?step=%EF%BC%92", 400, "'step' must be an integer"),
        ("/api/clips/09_06/poses?step=1_0", 400, "'step' must be an integer"),
        ("/api/clips/09_06/poses?step=%202", 400, "'step' must be an integer"),
        ("/api/clips/09_06/poses?rate=%EF%BC%93%EF%BC%90", 400, "'rate' must be a number"),
        ("/api/clips/09_06/poses?rate=inf", 400, "'rate' must be a number"),
        ("/api/clips/09_06/poses?step=2&step=3", 400, "parameter 'step' is given 2 times"),
        ("/api/clips?limit=5&limit=5", 400, "parameter 'limit' is given 2 times"),
        ("/api/clips/09_06/segments?model=old", 404, "no segments"),
        ("/api/clips/09_06/similar?k=0", 400, "'k' must be an integer in 1..50"),
        ("/api/clips/09_06/similar?by=magic", 400, "'by' must be one of auto"),
        ("/api/clips/09_06/similar?by=vectors", 404, "no clip vectors of clip '09_06'"),
        ("/api/clips/09_06/similar?by=neighbors&level=3", 404, "no stored neighbours"),
        ("/api/clips/09_06/string?level=12", 404, "no motion string of 'cb' at level 12"),
        ("/api/clips/09_06/string?codebook=zz", 404, "no motion string of codebook 'zz'"),
        ("/api/subclip", 400, "'clip' is required"),
        ("/api/subclip?clip=nope", 404, "no clip 'nope'"),
        ("/api/subclip?clip=09_06&first=100&last=50", 400, "1 <= first <= last <= 141"),
        ("/api/subclip?clip=09_06&level=3", 404, "no sub-clip index"),
        ("/api/nothing", 404, "no such page or endpoint"),
    ],
)
def test_bad_requests_get_a_json_error(client, url, status, message):
    r = client.get(url)
    assert r.status_code == status, r.text
    body = r.json()
    assert set(body) == {"error"} and "Traceback" not in body["error"]
    assert re.search(message, body["error"]), body["error"]


def test_a_file_path_is_never_read_as_a_query(client, data_dir):
    # The pipeline's search takes an AMC path as a query; the API must refuse one.
    path = str(data_dir / "cmu" / "amc" / "09_06.amc")
    for url in (f"/api/subclip?clip={path}", f"/api/clips/{path.replace('/', '%2F')}/similar"):
        r = client.get(url)
        assert r.status_code == 404 and "error" in r.json(), (url, r.text)


def test_post_is_refused(client):
    r = client.post("/api/clips")
    assert r.status_code == 405 and "error" in r.json()


def test_an_unexpected_error_is_a_500_without_a_traceback(viewer_db, monkeypatch):
    from mocapdb.viewer import api

    def boom(db, p):
        raise RuntimeError("secret internals")

    monkeypatch.setattr(api, "facets", boom)
    monkeypatch.setattr("mocapdb.viewer.app.ENDPOINTS", [("/api/facets", boom, ("model",))])
    with TestClient(create_app(viewer_db), raise_server_exceptions=False) as c:
        r = c.get("/api/facets")
    assert r.status_code == 500
    assert r.json() == {"error": "internal error (RuntimeError); see the server's log"}


# -- pages and static files -------------------------------------------------------------------


def test_pages_and_vendored_three_js(client):
    for url in ("/", f"/clips/{LONG}"):
        r = client.get(url)
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
        assert '"three"' in r.text or "mocapdb/" in r.text
        assert "http://" not in r.text and "https://" not in r.text  # no CDN
    r = client.get("/static/vendor/three.module.min.js")
    assert r.status_code == 200 and "javascript" in r.headers["content-type"]
    assert "REVISION" in r.text[:5000] or "170" in r.text[:2000]
    assert client.get("/static/vendor/LICENSE").status_code == 200
    assert client.get("/static/../app.py").status_code == 404


# -- read-only, and a writer in another process --------------------------------------------------


def test_requests_write_nothing(viewer_db, tmp_path):
    folder = tmp_path / "copy"
    folder.mkdir()
    for p in viewer_db.parent.glob(viewer_db.name + "*"):
        (shutil.copytree if p.is_dir() else shutil.copy)(p, folder / p.name)
    db = folder / viewer_db.name
    before = {p.name: file_digest(p) for p in folder.glob("*") if p.is_file()}
    with TestClient(create_app(db)) as c:
        for url in (
            "/api/facets",
            "/api/clips?sort=confidence",
            f"/api/clips/{LONG}",
            f"/api/clips/{LONG}/poses?rate=30",
            f"/api/clips/{LONG}/segments",
            f"/api/clips/{LONG}/similar",
            f"/api/clips/{LONG}/string",
            f"/api/subclip?clip={LONG}&first=1&last=200",
        ):
            assert c.get(url).status_code == 200, url
    after = {p.name: file_digest(p) for p in folder.glob("*") if p.is_file()}
    assert after == before


WRITER = """
import sys, mocapdb
db = mocapdb.connect(sys.argv[1])
print("open", flush=True)
sys.stdin.readline()
db.close()
"""


def test_503_while_another_process_writes_then_200(viewer_db, tmp_path):
    folder = tmp_path / "locked"
    folder.mkdir()
    for p in viewer_db.parent.glob(viewer_db.name + "*"):
        (shutil.copytree if p.is_dir() else shutil.copy)(p, folder / p.name)
    db = folder / viewer_db.name
    app = create_app(db, ServeOptions(lock_retries=2, lock_wait_s=0.01))
    writer = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(db)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert writer.stdout.readline().strip() == "open"
        with TestClient(app) as c:
            r = c.get("/api/clips")
            assert r.status_code == 503
            assert "being written by another process" in r.json()["error"]
            assert r.headers["retry-after"] == "5"
            writer.stdin.write("\n")
            writer.stdin.flush()
            writer.wait(timeout=30)
            assert c.get("/api/clips").json()["total"] == 9
    finally:
        if writer.poll() is None:
            writer.kill()
            writer.wait()


def test_answers_are_cached_until_the_database_changes(viewer_db, tmp_path):
    folder = tmp_path / "cached"
    folder.mkdir()
    for p in viewer_db.parent.glob(viewer_db.name + "*"):
        (shutil.copytree if p.is_dir() else shutil.copy)(p, folder / p.name)
    db = folder / viewer_db.name
    with TestClient(create_app(db)) as c:
        first = c.get("/api/clips?unknown=1")
        again = c.get("/api/clips?unknown=1")
        assert (first.headers["x-cache"], again.headers["x-cache"]) == ("miss", "hit")
        assert again.json() == first.json() and first.json()["total"] == 3
        with mocapdb.connect(db) as w:
            w.execute("DELETE FROM predictions WHERE clip_id = 'HDM_bd_squat1Reps_001_120'")
        changed = c.get("/api/clips?unknown=1")
        assert changed.headers["x-cache"] == "miss" and changed.json()["total"] == 4
    with TestClient(create_app(db, ServeOptions(cache_bytes=0))) as c:
        assert {c.get("/api/facets").headers["x-cache"] for _ in range(2)} == {"miss"}


def test_a_corpus_with_nothing_but_clips(tmp_path, data_dir):
    # Just ingested: no model, strings, neighbours or index yet; the viewer still works.
    (tmp_path / "amc").mkdir()
    shutil.copy(data_dir / "cmu" / "amc" / "09_06.amc", tmp_path / "amc")
    shutil.copytree(data_dir / "cmu" / "asf", tmp_path / "asf")
    db = tmp_path / "bare.duckdb"
    with mocapdb.connect(db) as w:
        assert ingest(w, [tmp_path / "amc"]).ok
    with TestClient(create_app(db)) as c:
        body = ok(c, "/api/clips")
        assert body["model"] is None and body["total"] == 1 and body["rows"][0]["label"] is None
        assert ok(c, "/api/facets")["labels"] == []
        assert ok(c, "/api/clips/09_06")["scores"] == []
        assert ok(c, "/api/clips/09_06/poses?rate=30")["frames"] == 36
        assert ok(c, "/api/clips/09_06/segments")["segments"] == []
        for url in (
            "/api/clips/09_06/similar",
            "/api/clips/09_06/string",
            "/api/subclip?clip=09_06",
        ):
            r = c.get(url)
            assert r.status_code == 404 and "mocapdb " in r.json()["error"], r.text


def test_serve_refuses_a_missing_database(tmp_path):
    from click.testing import CliRunner

    from mocapdb.cli import main

    r = CliRunner().invoke(main, ["serve", "--db", str(tmp_path / "none.duckdb")])
    assert r.exit_code == 1 and "no database at" in r.output


def _serve(db, port):
    return subprocess.Popen(
        [sys.executable, "-m", "mocapdb", "serve", "--db", str(db), "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_serve_on_a_port_in_use_is_one_error_line_and_serving_is_never_said(viewer_db):
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = _serve(viewer_db, port)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    message = f"Error: cannot listen on 127.0.0.1:{port}: Address already in use"
    assert err.strip().splitlines() == [message], err


def test_serve_answers_on_the_socket_it_bound(viewer_db):
    import socket
    import time
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = _serve(viewer_db, port)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                body = urllib.request.urlopen(f"http://127.0.0.1:{port}/api/facets", timeout=2)
                assert "models" in json.loads(body.read())
                break
            except OSError:
                assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
                time.sleep(0.1)
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    assert err.startswith(f"serving {viewer_db.name} on http://127.0.0.1:{port}/"), err
