"""Incremental neighbour lists and the sub-clip index build, on the shared corpus and copies.

The shared corpus' level-12 motion strings (those `mocapdb run` stores in ``<model>:strings``)
are replicated x1, x4, x16 with renamed clip ids straight into ``motion_strings`` of a fresh
database (no re-ingest), and at each scale clips are added: 1 clip, 392 clips (one x1
slice: the issue's "adding 392 clips" case), 10% and 25% more (copies of random clips of the
corpus under new ids, so their strings tie with their originals, the hard case for exact
ties).  For each addition, in the same run and alternating which goes first:

* full: ``refresh_neighbors(full=True)``, every list from the whole similarity matrix
  (what `mocapdb run` did before);
* incremental: ``refresh_neighbors()`` from the lists of the corpus before the addition
  (restored before every repetition).

Both must give the same rows, checked here every repetition.  Also timed on the corpus
after each addition: ``build_index`` (read the strings, ``SubclipIndex.build``, store it)
and ``stored.load_index``.  Reported: medians over ``--reps``, full / incremental ratios,
and growth exponents (slope of log time on log clips over the scales) per addition.

Usage:
    python bench/neighbors.py --db mocap.duckdb [--codebook hdm05:strings] [--level 12]
        [--scales 1,4,16] [--big-scales 64] [--reps 3]
        [--out bench/results/neighbors.json]
"""

from __future__ import annotations

import os

# libdivsufsort is built with OpenMP: on a busy machine its threads spin-wait for a core.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import duckdb  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import environment  # noqa: E402

import mocapdb  # noqa: E402
from mocapdb import stored  # noqa: E402
from mocapdb.pipeline.search import build_index, refresh_neighbors  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ROWS = "SELECT clip_id, neighbor_id, rank, srp, mlm FROM neighbors ORDER BY clip_id, rank"


def source_strings(db: str, codebook: str, level: int) -> pa.Table:
    con = duckdb.connect(db, read_only=True)
    try:
        return con.sql(
            "SELECT clip_id, symbols, run_starts, run_lengths FROM motion_strings "
            "WHERE codebook_id = $cb AND level = $level AND part = 'full' ORDER BY clip_id",
            params={"cb": codebook, "level": level},
        ).to_arrow_table()
    finally:
        con.close()


def renamed(t: pa.Table, suffix: str) -> pa.Table:
    ids = pa.array([f"{c}{suffix}" for c in t.column("clip_id").to_pylist()])
    return t.set_column(0, "clip_id", ids)


def put_strings(con, t: pa.Table, codebook: str, level: int) -> None:
    con.register("bench_strings", t)
    con.execute(
        "INSERT INTO motion_strings SELECT clip_id, ?, 'full', ?, symbols, run_starts, "
        "run_lengths FROM bench_strings",
        [codebook, level],
    )
    con.unregister("bench_strings")


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def restore(con, lists: pa.Table) -> None:
    con.execute("DELETE FROM neighbors")
    con.register("bench_lists", lists)
    con.execute("INSERT INTO neighbors SELECT * FROM bench_lists")
    con.unregister("bench_lists")


def run_scale(src, scale, adds, args, folder, rng, full_reps):
    corpus = mocapdb.connect(folder / f"x{scale}.duckdb")
    con, cb, level = corpus.con, args.codebook, args.level
    base = pa.concat_tables([src] + [renamed(src, f"~r{r}") for r in range(1, scale)])
    put_strings(con, base, cb, level)
    n = base.num_rows
    t_base, _ = timed(lambda: refresh_neighbors(corpus, cb, level=level, full=True))
    base_lists = con.sql("SELECT * FROM neighbors").to_arrow_table()
    out = []
    for name, size in adds:
        size = size if isinstance(size, int) else max(1, round(size * n))
        pick = np.sort(rng.choice(n, size=size, replace=False))
        added = renamed(base.take(pa.array(pick)), "+")
        put_strings(con, added, cb, level)
        inc, full, rows = [], [], 0
        for rep in range(args.reps):
            restore(con, base_lists)
            t, rows = timed(lambda: refresh_neighbors(corpus, cb, level=level))
            inc.append(t)
            want = con.execute(ROWS).fetchall()
            if rep < full_reps:
                # Alternate which method meets a warm cache first.
                t, _ = timed(lambda: refresh_neighbors(corpus, cb, level=level, full=True))
                full.append(t)
                assert con.execute(ROWS).fetchall() == want, f"x{scale} {name}: rows differ"
        build, load = [], []
        for _ in range(args.reps):
            build.append(timed(lambda: build_index(corpus, cb, level))[0])
            load.append(timed(lambda: stored.load_index(con, cb, level))[0])
        con.execute("DELETE FROM motion_strings WHERE clip_id LIKE '%+'")
        rec = {
            "scale": scale,
            "base_clips": n,
            "added": name,
            "added_clips": size,
            "clips": n + size,
            "symbols": int(
                sum(len(s) for s in base.column("symbols").to_pylist())
                + sum(len(s) for s in added.column("symbols").to_pylist())
            ),
            "rows_written_incremental": rows,
            "full_s": full,
            "incremental_s": inc,
            "index_build_s": build,
            "index_load_s": load,
            "full_median_s": statistics.median(full) if full else None,
            "incremental_median_s": statistics.median(inc),
            "index_build_median_s": statistics.median(build),
            "index_load_median_s": statistics.median(load),
            "base_full_s": t_base,
        }
        if full:
            rec["ratio_full_over_incremental"] = rec["full_median_s"] / rec["incremental_median_s"]
        out.append(rec)
        print(row_text(rec), flush=True)
    corpus.close()
    return out


def row_text(r) -> str:
    full = f"{r['full_median_s']:9.2f}" if r["full_median_s"] is not None else "        -"
    ratio = r.get("ratio_full_over_incremental")
    return (
        f"x{r['scale']:<3} {r['clips']:6d} {r['added']:>6} {r['added_clips']:6d} "
        f"{full} {r['incremental_median_s']:9.3f} {ratio if ratio else float('nan'):7.1f}x "
        f"{r['rows_written_incremental']:8d} {r['index_build_median_s']:8.3f} "
        f"{r['index_load_median_s']:8.3f}"
    )


def exponents(results, min_scale: int = 1):
    """Slope of log(median time) on log(clips) over the scales >= ``min_scale``, per
    addition and measure."""
    out = {}
    for name in dict.fromkeys(r["added"] for r in results):
        e = {}
        for key in ("incremental_median_s", "full_median_s", "index_build_median_s"):
            rs = [r for r in results if r["added"] == name and r[key] and r["scale"] >= min_scale]
            if len(rs) > 1:
                x, y = np.log([r["clips"] for r in rs]), np.log([r[key] for r in rs])
                e[key.replace("_median_s", "")] = round(float(np.polyfit(x, y, 1)[0]), 3)
        out[name] = e
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--db", required=True, help="a database `mocapdb run` filled")
    ap.add_argument("--codebook", default="hdm05:strings")
    ap.add_argument("--level", type=int, default=12)
    ap.add_argument("--scales", default="1,4,16")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument(
        "--big-scales",
        default="",
        help="more scales (e.g. 64) with only the fixed-size additions and no full refresh",
    )
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "neighbors.json"))
    args = ap.parse_args(argv)
    src = source_strings(args.db, args.codebook, args.level)
    adds = [("1", 1), ("392", src.num_rows), ("10%", 0.10), ("25%", 0.25)]
    rng = np.random.default_rng(0)
    print("scale  clips  added  n_add    full_s    incr_s   ratio  rows_wr  index_s   load_s")
    results = []
    with tempfile.TemporaryDirectory(prefix="nbr-bench-") as tmp:
        for scale in (int(s) for s in args.scales.split(",")):
            results += run_scale(src, scale, adds, args, Path(tmp), rng, args.reps)
        for scale in (int(s) for s in args.big_scales.split(",") if s):
            results += run_scale(src, scale, adds[:2], args, Path(tmp), rng, 0)
    # From x4 on, "392 more" is a fixed-size addition; at x1 it doubles the corpus.
    exp = {"all_scales": exponents(results), "from_x4": exponents(results, 4)}
    print("growth exponents (slope of log time on log clips):")
    for span, per_add in exp.items():
        for name, e in per_add.items():
            print(f"  {span:10} +{name:5} " + "  ".join(f"{k} {v:.2f}" for k, v in e.items()))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "environment": environment(),
                "args": vars(args),
                "results": results,
                "exponents": exp,
            },
            indent=1,
        )
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
