"""How the main job's cost grows with the corpus: the shared corpus replicated x1, x4, x16.

A slice is a copy of the whole shared corpus (HDM05, CMU, CMU extra, the iClone BVH trials)
with renamed subjects, so clip ids stay unique and every copy pairs with its own skeleton
file: slice k renames CMU subject ``NN`` to ``1000k + NN`` and HDM05 actor ``bd`` to ``bd``
and a letter. Files are hard links (no bytes copied) where the filesystem allows, else copies.
The model is trained on slice 0's HDM05 labels only, so training costs the same at every
scale and everything else grows with the corpus.

For each scale: `mocapdb run` from empty (wall time of each step, from the arrival of its
line on stderr; peak RSS of the job and of its worker processes), the re-run with nothing
new, and adding one more slice (392 AMC clips + 40 BVH) to the grown corpus. Then the
exponent of each step's growth (slope of log time over log clips, 1 = linear). While the
first run works, a reader opens the database read-only every 0.5 s and counts clips: its
latencies show whether queries get in. Finally, on one scale, the job from empty with
``--executor serial``, ``processes --workers 2`` and ``dask --workers 2`` side by side.

    python bench/scale.py [--scales 1,4,16] [--executors-at 1] [--work /tmp/scale]

Prints tables, writes bench/results/scale.json.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import environment, write_json  # noqa: E402

import mocapdb  # noqa: E402
from mocapdb.errors import DatabaseLockedError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
_CMU = re.compile(r"^(\d+)_(.*)$")
_HDM = re.compile(r"^HDM_([A-Za-z]+)(_.*)?$")
_MOTION = (".amc", ".bvh", ".asf")


# -- replicas -----------------------------------------------------------------------------


def renamed(stem: str, k: int) -> str:
    """A clip id, subject or skeleton file stem of slice ``k`` (slice 0 keeps its names)."""
    if k == 0:
        return stem
    if m := _CMU.match(stem):
        return f"{1000 * k + int(m.group(1))}_{m.group(2)}"
    if stem.isdigit():  # a CMU subject / ASF stem
        return str(1000 * k + int(stem))
    if m := _HDM.match(stem):
        return f"HDM_{m.group(1)}{chr(ord('a') + k - 1)}{m.group(2) or ''}"
    if stem.isalpha():  # an HDM05 actor
        return stem + chr(ord("a") + k - 1)
    raise ValueError(f"no renaming rule for {stem!r}")


def add_slice(data: Path, out: Path, k: int) -> int:
    """Slice ``k`` of ``data`` under ``out/slice<k>``; returns the motion files it holds."""
    dest = out / f"slice{k:02d}"
    n = 0
    for src in sorted(data.rglob("*")):
        rel = src.relative_to(data)
        if src.is_dir() or src.suffix.lower() not in (*_MOTION, ".csv"):
            continue
        if src.suffix == ".csv":  # clips and labels tables: same name, renamed rows
            target = dest / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(_renamed_csv(src.read_text(), k))
            continue
        target = dest / rel.parent / (renamed(src.stem, k) + src.suffix)
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(src, target)
        except OSError:
            shutil.copy2(src, target)
        n += src.suffix.lower() in (".amc", ".bvh")
    return n


def _renamed_csv(text: str, k: int) -> str:
    rows = list(csv.DictReader(io.StringIO(text)))
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=list(rows[0]))
    w.writeheader()
    for r in rows:
        r["clip_id"] = renamed(r["clip_id"], k)
        if r.get("subject"):
            r["subject"] = renamed(r["subject"], k)
        w.writerow(r)
    return out.getvalue()


# -- one run of the job -------------------------------------------------------------------

CHILD = """
import json, resource, sys, time
from mocapdb.cli.app import main
t = time.perf_counter()
try:
    main(sys.argv[2:], standalone_mode=False)
finally:
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    with open(sys.argv[1], "w") as f:
        json.dump({"rss_mb": own / 1024, "worker_rss_mb": kids / 1024,
                   "job_s": time.perf_counter() - t}, f)
"""


class Reader(threading.Thread):
    """Opens the database read-only every ``every_s`` and counts clips, timing each."""

    def __init__(self, db: Path, every_s: float = 0.5):
        super().__init__(daemon=True)
        self.db, self.every_s, self.stop = db, every_s, threading.Event()
        self.latencies: list[float] = []
        self.started: list[float] = []  # perf_counter at each answered query's start
        self.failures = 0

    def run(self):
        while not self.stop.wait(self.every_s):
            if not self.db.exists():
                continue
            t = time.perf_counter()
            try:
                c = mocapdb.connect(self.db, read_only=True, wait_s=30)
                c.execute("SELECT count(*) FROM clips").fetchone()
                c.close()
            except DatabaseLockedError:
                self.failures += 1
                continue
            except mocapdb.errors.MocapdbError:
                continue  # the job is creating the database
            self.latencies.append(time.perf_counter() - t)
            self.started.append(t)


def run_job(source: Path, db: Path, labels: Path, extra=(), reader=False) -> dict:
    """One `mocapdb run`; per-step seconds from its stderr lines, RSS, total time."""
    stats = db.with_suffix(".stats.json")
    cmd = [sys.executable, "-c", CHILD, str(stats), "run", str(source), "--db", str(db)]
    cmd += ["--model", "hdm05", "--labels", str(labels), "--labels-source", "hdm05", *extra]
    poll = Reader(db) if reader else None
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if poll:
        poll.start()
    steps: dict[str, float] = {}
    ends: list[tuple[float, str]] = []  # (perf_counter at a step's line, step)
    last = t0
    lines = []
    for line in proc.stderr:
        now = time.perf_counter()
        lines.append(line.rstrip())
        step = line.split(":", 1)[0].strip()
        if re.fullmatch(r"[a-z -]+", step) and step not in ("failed", "skipped"):
            # A step's line comes when it ends (segment prints one per clip): the time
            # since the previous line is that step's.
            steps[step] = steps.get(step, 0.0) + now - last
            ends.append((now, step))
            last = now
    rc = proc.wait()
    wall = time.perf_counter() - t0
    if poll:
        poll.stop.set()
        poll.join()
    if rc != 0:
        raise SystemExit(f"job failed ({rc}): {' | '.join(lines[-5:])}")
    out = json.loads(stats.read_text()) | {"wall_s": wall, "steps": steps}
    if poll:
        lat = poll.latencies
        out["reader"] = {
            "queries": len(lat),
            "failed": poll.failures,
            "median_s": statistics.median(lat) if lat else None,
            "max_s": max(lat) if lat else None,
            "max_during": _step_at(ends, poll.started[lat.index(max(lat))]) if lat else None,
        }
    return out


def _step_at(ends: list[tuple[float, str]], t: float) -> str:
    """The step running at ``t``: the first whose line came after it."""
    return next((step for end, step in ends if end >= t), "after the last step")


def n_clips(db: Path) -> int:
    c = mocapdb.connect(db, read_only=True, wait_s=30)
    try:
        return c.execute("SELECT count(*) FROM clips").fetchone()[0]
    finally:
        c.close()


# -- the benchmark ------------------------------------------------------------------------


def exponent(xs, ys):
    """Least-squares slope of log y over log x (None with fewer than two sizes)."""
    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys, strict=True) if y and y > 0]
    if len(pts) < 2:
        return None
    mx = statistics.fmean(p[0] for p in pts)
    my = statistics.fmean(p[1] for p in pts)
    den = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / den if den else None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--scales", default="1,4,16")
    ap.add_argument("--executors-at", type=int, default=1, help="scale of the executor runs")
    ap.add_argument("--no-executors", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--work", type=Path, default=Path("/tmp/mocapdb-scale"))
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "scale.json")
    ap.add_argument("--keep", action="store_true", help="keep the last scale's database")
    args = ap.parse_args(argv)
    scales = [int(s) for s in args.scales.split(",") if s]  # "": the executor runs only
    labels = args.data / "hdm05" / "labels.csv"
    shutil.rmtree(args.work, ignore_errors=True)
    args.work.mkdir(parents=True)
    default = ["--executor", "processes", "--workers", str(args.workers)]
    results = {"environment": environment(), "scales": []}

    for s in scales:
        src = args.work / f"x{s}"
        files = sum(add_slice(args.data, src, k) for k in range(s))
        db = args.work / f"x{s}.duckdb"
        print(f"x{s}: {files} motion files", flush=True)
        empty = run_job(src, db, labels, default, reader=True)
        clips = n_clips(db)
        rerun = run_job(src, db, labels, default)
        add_slice(args.data, src, s)  # one more x1 slice
        added = run_job(src, db, labels, default)
        row = {"scale": s, "clips": clips, "from_empty": empty, "rerun": rerun, "add_x1": added}
        results["scales"].append(row)
        print(
            f"  from empty {empty['wall_s']:.1f} s (peak RSS {empty['rss_mb']:.0f} MB, "
            f"workers {empty['worker_rss_mb']:.0f} MB), re-run {rerun['wall_s']:.1f} s, "
            f"+x1 {added['wall_s']:.1f} s; reader {empty.get('reader')}",
            flush=True,
        )
        if args.keep and s == scales[-1]:
            continue
        db.unlink()
        shutil.rmtree(src)
        for leftover in args.work.glob(f"x{s}.duckdb*"):
            shutil.rmtree(leftover) if leftover.is_dir() else leftover.unlink()

    rows = results["scales"]
    if rows:
        _growth_table(results, rows)
    if not args.no_executors:
        _executor_runs(args, labels, default, results)
    write_json(args.out, results)


def _growth_table(results, rows):
    steps = sorted({k for r in rows for k in r["from_empty"]["steps"]})
    clips = [r["clips"] for r in rows]
    growth = {
        st: exponent(clips, [r["from_empty"]["steps"].get(st, 0.0) for r in rows]) for st in steps
    }
    growth["total"] = exponent(clips, [r["from_empty"]["wall_s"] for r in rows])
    growth["rerun"] = exponent(clips, [r["rerun"]["wall_s"] for r in rows])
    growth["add_x1"] = exponent(clips, [r["add_x1"]["wall_s"] for r in rows])
    results["growth_exponent"] = growth

    print("\nFrom empty, seconds per step (peer: the same job at other scales)")
    print(f"{'step':<16}" + "".join(f"{'x' + str(r['scale']):>10}" for r in rows) + "  exponent")
    for st in [*steps, "total"]:
        vals = [
            r["from_empty"]["wall_s"] if st == "total" else r["from_empty"]["steps"].get(st, 0.0)
            for r in rows
        ]
        g = growth[st]
        print(f"{st:<16}" + "".join(f"{v:>10.1f}" for v in vals) + f"  {_fmt(g)}")
    for key, name in (("rerun", "re-run"), ("add_x1", "+ x1 slice")):
        vals = [r[key]["wall_s"] for r in rows]
        print(f"{name:<16}" + "".join(f"{v:>10.1f}" for v in vals) + f"  {_fmt(growth[key])}")
    rss = [r["from_empty"]["rss_mb"] for r in rows]
    print(f"{'peak RSS MB':<16}" + "".join(f"{v:>10.0f}" for v in rss))


def _executor_runs(args, labels, default, results):
    s = args.executors_at
    src = args.work / f"exec-x{s}"
    for k in range(s):
        add_slice(args.data, src, k)
    runs = {}
    for name, extra in (
        ("serial", ["--executor", "serial"]),
        (f"processes({args.workers})", default),
        (f"dask({args.workers})", ["--executor", "dask", "--workers", str(args.workers)]),
    ):
        db = args.work / f"exec-{name.split('(')[0]}.duckdb"
        runs[name] = run_job(src, db, labels, extra)
    results["executors"] = {"scale": s, "runs": runs}
    base = runs["serial"]
    print(f"\nExecutors at x{s}, from empty: seconds per step (speed-up over serial)")
    names = list(runs)
    print(f"{'step':<16}" + "".join(f"{n:>22}" for n in names))
    for st in sorted({k for r in runs.values() for k in r["steps"]}) + ["total"]:
        cells = []
        for n in names:
            v = runs[n]["wall_s"] if st == "total" else runs[n]["steps"].get(st, 0.0)
            b = base["wall_s"] if st == "total" else base["steps"].get(st, 0.0)
            cells.append(f"{v:.1f} ({b / v:.2f}x)" if v > 0 else "-")
        print(f"{st:<16}" + "".join(f"{c:>22}" for c in cells))


def _fmt(g):
    return "-" if g is None else f"{g:.2f}"


if __name__ == "__main__":
    main()
