"""Encoding benchmark on the real corpus: TSVQ fit, greedy and full-search encoding, the SQL
UDF beside the kernel (compiled, kernels/tsvq_loops.py) and the numpy descent before it, and
how often greedy and full search disagree.

Everything runs in one process on the same arrays. Variants that are compared run
interleaved, once each per repetition, and the figures are medians over repetitions; a
ratio is the median of the per-repetition ratios (both sides measured seconds apart, so a
load spike from other users of the machine hits both). The machine is shared and noisy:
ratios within one run are the figures to quote.

The vectors are the `raw` features of every clip of the dominant width (the 59-d ASF/AMC
skeletons); the BVH rigs (300-d, 303-d) are encoded through SQL as well, with a codebook of
their own width, to show one function serves every width.

Usage: python bench/encode.py [--data ../shared/data] [--reps 7] [--sections fit,udf,full,levels]
       [--out bench/results/encode.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow as pa
from common import environment

import mocapdb
from mocapdb.kernels.features import Representation
from mocapdb.kernels.tsvq import encode_full, encode_greedy, fit_tsvq, quantization_error
from mocapdb.pipeline.codebooks import iter_clip_features, store_codebooks
from mocapdb.pipeline.ingest import ingest
from mocapdb.udfs import arrow_columns, tsvq_udf

ROOT = Path(__file__).resolve().parents[1]
TRAIN = "SELECT clip_id FROM clips WHERE corpus = 'hdm05' AND subject IN ('bd', 'bk', 'dg')"
SECTIONS = ("fit", "udf", "full", "levels")
VARIANTS = {
    "kernel": "encode_greedy(tree, X), the compiled descent",
    "kernel_before": "the numpy descent (gathered plane rows, row-wise einsum, 2048-row blocks)",
    "sql_fixed": "tsvq_encode over a staged FLOAT[59] Arrow table (what the encode stage runs)",
    "sql_list": "tsvq_encode over a staged FLOAT[] list table",
    "sql_before": "tsvq_encode's code path around the kernel before, FLOAT[59] in",
    "sql_transfer": "a UDF of the same arguments returning zeros: DuckDB's scan, export, call",
    "sql_transfer_vector_only": "sql_transfer without the two VARCHAR arguments",
    "sql_adapters": "sql_transfer + the UDF's column adapters (types, keys, vectors)",
    "sql_transfer_evict": "sql_transfer + sweeping 2 MB per call (the kernel's working set)",
    "sql_fixed_2_threads": "sql_fixed with SET threads = 2 (the kernel uses one core)",
    "frames_pose_double": "tsvq_encode(pose[4:]) straight from the frames view (Parquet read)",
    "frames_pose_float_list": "the same with pose[4:]::FLOAT[]",
    "native_subset": "a type='native' UDF (one Python call per row), every 9th frame",
}
GOALS = {
    "fit_all_depth13_s": 10,
    "greedy_frames_per_s": 1_000_000,
    "udf_overhead": 1.3,
    "full_speedup_vs_prototype": 10,
}


def naive_full(tree, X, level):
    """The prototype's full search: one float64 (n, K) distance matrix, then argmin."""
    C = tree.codebook(level).astype(np.float64)
    X = X.astype(np.float64)
    d = (X**2).sum(1)[:, None] - 2 * X @ C.T + (C**2).sum(1)[None, :]
    return d.argmin(1)


# -- the code before this benchmark's changes, as the baseline of the same run ------------


def previous_greedy(tree, X):
    """encode_greedy in numpy, as it was before the compiled descent (kernels/tsvq_loops.py):
    an isfinite pass over X, then per level a gather of each row's plane and a row-wise
    einsum, in 2048-row blocks."""
    X = np.ascontiguousarray(X, dtype=np.float32)
    assert np.isfinite(X).all()
    codes = np.zeros(len(X), dtype=np.int64)
    root = tree.centroids[0][0]
    rows = min(2048, len(X))
    xc_buf, w_buf = np.empty((2, rows, tree.dim), dtype=np.float32)
    dot_buf, t_buf = np.empty((2, rows), dtype=np.float32)
    side_buf = np.empty(rows, dtype=bool)
    for s in range(0, len(X), 2048):
        m = min(2048, len(X) - s)
        xc = np.subtract(X[s : s + m], root, out=xc_buf[:m])
        code = codes[s : s + m]
        wg, dots, tg, side = w_buf[:m], dot_buf[:m], t_buf[:m], side_buf[:m]
        for w, t in tree._planes:
            np.take(w, code, axis=0, out=wg, mode="clip")
            np.einsum("ij,ij->i", xc, wg, out=dots)
            np.take(t, code, out=tg, mode="clip")
            np.greater(dots, tg, out=side)
            code <<= 1
            code += side
    return codes


def udf_around(tree, kernel):
    """tsvq_encode's own code path (column adapters, result) around ``kernel(tree, X)``."""

    class Cache:
        def get(self, *key):
            return tree

    def fn(codebook_ids, parts, vectors):
        return tsvq_udf._encode(Cache(), "b", codebook_ids, parts, vectors, kernel)

    return fn


# -- helpers -----------------------------------------------------------------------------


def timed(fn, reps):
    times, out = [], None
    for _ in range(reps):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, statistics.median(times), times


def interleaved(variants: dict, reps: int, cpu: dict | None = None) -> dict:
    """Run every variant once per repetition, in turn; wall seconds per variant per rep.
    ``cpu``, when given, receives the process CPU seconds of the same runs (steadier than
    wall time on a shared machine; with one DuckDB thread the query runs on this one)."""
    runs = {k: [] for k in variants}
    for name in variants if cpu is not None else ():
        cpu[name] = []
    for _ in range(reps):
        for name, fn in variants.items():
            t, c = time.perf_counter(), time.process_time()
            fn()
            runs[name].append(time.perf_counter() - t)
            if cpu is not None:
                cpu[name].append(time.process_time() - c)
    return runs


def paired(runs, a, b) -> float:
    """Median over repetitions of time(a) / time(b)."""
    return statistics.median(x / y for x, y in zip(runs[a], runs[b], strict=True))


def log(msg):
    print(msg, file=sys.stderr, flush=True)


def fsl(X):
    return pa.FixedSizeListArray.from_arrays(pa.array(X.ravel()), X.shape[1])


def set_row(codebook_id, rep, n):
    return {
        "codebook_id": codebook_id,
        "representation": str(rep),
        "parts": ["full"],
        "depth": 13,
        "n_iter": 20,
        "subsample": 4,
        "random_state": 0,
        "clips": [],
        "clips_query": None,
        "n_frames": n,
        "fit_seconds": 0.0,
    }


# -- sections ----------------------------------------------------------------------------


def bench_fit(X_train, X_all, reps):
    fits = {}
    for name, X in (("hdm05_train", X_train), ("all", X_all)):
        for sub in (1, 4):
            tree, med, times = timed(
                lambda X=X, sub=sub: fit_tsvq(X, 13, subsample=sub, random_state=0), reps
            )
            fits[f"{name}_sub{sub}"] = {
                "frames": len(X),
                "median_s": med,
                "runs_s": times,
                "qerr_l13": quantization_error(tree, X, encode_greedy(tree, X), 13),
            }
            log(f"fit {name} subsample {sub}: {med:.2f} s")
    return fits


def bench_udf(con, tree, X32, others, reps):
    """SQL UDF vs the kernel, greedy level 13, same frames, interleaved."""
    n = len(X32)
    rows_per_call = Counter()

    def zeros(*args):  # DuckDB's share: scan, Arrow export of the arguments, call, import
        rows_per_call[len(args[-1])] += 1
        return pa.array(np.zeros(len(args[-1]), np.uint32))

    def adapters(codebook_ids, parts, vectors):  # + the UDF's column adapters
        ids = arrow_columns.text(codebook_ids, "b", "codebook_id")
        prt = arrow_columns.text(parts, "b", "part")
        for _ in arrow_columns.key_groups(ids, prt):
            arrow_columns.vectors(vectors, tree.dim, "b", "c")
        return pa.array(np.zeros(len(ids), np.uint32))

    def native(cb, part, vector):  # type="native": one Python call per row
        return int(encode_greedy(tree, np.asarray(vector, np.float32)[None, :])[0])

    raw = con.con  # a bench-only function is registered on the raw connection
    raw.create_function("bench_zeros", zeros, None, "UINTEGER", type="arrow")
    raw.create_function("bench_adapters", adapters, None, "UINTEGER", type="arrow")
    raw.create_function("bench_native", native, None, "UINTEGER", side_effects=False)
    raw.create_function(
        "tsvq_encode_before",
        udf_around(tree, previous_greedy),
        None,
        "UINTEGER",
        type="arrow",
        side_effects=False,
    )
    sweep = np.ones(1 << 18, np.float32), np.empty(1 << 18, np.float32)  # 1 MB read, 1 written

    def evict(*args):  # DuckDB's share when each call also streams 2 MB, as the kernel does
        np.multiply(sweep[0], 1.0, out=sweep[1])
        return pa.array(np.zeros(len(args[-1]), np.uint32))

    raw.create_function("bench_evict", evict, None, "UINTEGER", type="arrow")
    con.register("staged_fixed", pa.table({"vector": fsl(X32)}))
    con.register("staged_list", pa.table({"vector": fsl(X32).cast(pa.list_(pa.float32()))}))
    sub = X32[:: max(1, n // 20000)]
    con.register("staged_sub", pa.table({"vector": fsl(sub)}))
    amc = "clip_id IN (SELECT clip_id FROM clips WHERE format = 'amc')"

    def q(sql, threads=1):
        def run():
            con.execute(f"SET threads = {threads}")
            return con.execute(sql).fetchall()[0][0]

        return run

    def total(fn, table="staged_fixed", arg="vector", where=""):
        return f"SELECT sum({fn}('bench', 'full', {arg})::BIGINT) FROM {table}" + (
            f" WHERE {where}" if where else ""
        )

    kernel_codes = encode_greedy(tree, X32)
    assert np.array_equal(previous_greedy(tree, X32), kernel_codes), "kernel changed codes"
    want = int(kernel_codes.sum())
    variants = {
        "kernel": lambda: encode_greedy(tree, X32),
        "kernel_before": lambda: previous_greedy(tree, X32),
        "sql_fixed": q(total("tsvq_encode")),
        "sql_list": q(total("tsvq_encode", "staged_list")),
        "sql_before": q(total("tsvq_encode_before")),
        "sql_transfer": q(total("bench_zeros")),
        "sql_transfer_vector_only": q("SELECT sum(bench_zeros(vector)) FROM staged_fixed"),
        "sql_adapters": q(total("bench_adapters")),
        "sql_transfer_evict": q(total("bench_evict")),
        "sql_fixed_2_threads": q(total("tsvq_encode"), threads=2),
        "frames_pose_double": q(total("tsvq_encode", "frames", "pose[4:]", amc)),
        "frames_pose_float_list": q(total("tsvq_encode", "frames", "pose[4:]::FLOAT[]", amc)),
        "native_subset": q(total("bench_native", "staged_sub")),
    }
    for name in variants:
        if name.startswith(("sql_fixed", "sql_list", "sql_before", "frames")):
            assert variants[name]() == want, f"{name} and the kernel disagree"
    assert variants["native_subset"]() == int(encode_greedy(tree, sub).sum())
    log("UDF vs kernel: interleaved repetitions ...")
    cpu = {}
    runs = interleaved(variants, reps, cpu)
    con.execute("SET threads = 1")
    frames = {k: len(sub) if k == "native_subset" else n for k in variants}
    res = {
        name: {
            "frames": frames[name],
            "median_s": statistics.median(t),
            "frames_per_s": frames[name] / statistics.median(t),
            "vs_kernel": paired(runs, name, "kernel") * n / frames[name],
            "cpu_median_s": statistics.median(cpu[name]),
            "vs_kernel_cpu": paired(cpu, name, "kernel") * n / frames[name],
            "runs_s": t,
            "cpu_runs_s": cpu[name],
        }
        for name, t in runs.items()
    }
    res["variants"] = VARIANTS
    for key, source in (("", runs), ("_cpu", cpu)):
        res["udf_overhead" + key] = paired(source, "sql_fixed", "kernel")
        res["udf_overhead_before" + key] = paired(source, "sql_before", "kernel_before")
        res["speedup_vs_before" + key] = paired(source, "sql_before", "sql_fixed")
        res["kernel_speedup_vs_before" + key] = paired(source, "kernel_before", "kernel")
    # Where the UDF's time goes, by difference of CPU medians (ms for the whole corpus).
    med = {k: statistics.median(t) for k, t in cpu.items()}
    alone = {"sweep": lambda: [evict(X32[:1]) for _ in range(-(-n // 2048))]}
    sweep_cpu = {}
    interleaved(alone, reps, sweep_cpu)
    sweep_alone = statistics.median(sweep_cpu["sweep"])
    res["profile_cpu_ms"] = {
        "duckdb_scan_export_call_import": 1e3 * med["sql_transfer"],
        "of_which_slower_after_a_2mb_sweep": 1e3
        * (med["sql_transfer_evict"] - med["sql_transfer"] - sweep_alone),
        "of_which_two_varchar_arguments": 1e3
        * (med["sql_transfer"] - med["sql_transfer_vector_only"]),
        "column_adapters": 1e3 * (med["sql_adapters"] - med["sql_transfer"]),
        "kernel_and_result": 1e3 * (med["sql_fixed"] - med["sql_adapters"]),
        "kernel_alone": 1e3 * med["kernel"],
    }
    res["rows_per_udf_call"] = {str(k): v for k, v in sorted(rows_per_call.items())}

    # The UDF's cost beyond the kernel's, by code level: what does not grow with the levels
    # is paid per call whatever the kernel does (DuckDB's export, the call, the adapters).
    by_level = {}
    for level in (1, 7, 13):
        name = f"bench_level{level}"
        kernel = lambda t, X, level=level: encode_greedy(t, X, level)  # noqa: E731
        raw.create_function(name, udf_around(tree, kernel), None, "UINTEGER", type="arrow")
        by_level[f"kernel_{level}"] = lambda level=level: encode_greedy(tree, X32, level)
        by_level[f"sql_{level}"] = q(total(name))
    level_cpu = {}
    interleaved(by_level, reps, level_cpu)
    lm = {k: statistics.median(v) for k, v in level_cpu.items()}
    res["overhead_by_level_cpu_ms"] = {
        str(level): {
            "kernel": 1e3 * lm[f"kernel_{level}"],
            "sql": 1e3 * lm[f"sql_{level}"],
            "sql_minus_kernel": 1e3 * (lm[f"sql_{level}"] - lm[f"kernel_{level}"]),
        }
        for level in (1, 7, 13)
    }

    # Other widths: the BVH rigs, each through SQL with a codebook of its width.
    res["other_widths"] = {}
    for dim, X in others.items():
        t_dim = fit_tsvq(X, 13, subsample=4, random_state=0)
        store_codebooks(con, set_row(f"bench{dim}", "raw", len(X)), {"full": t_dim})
        con.register("staged_other", pa.table({"vector": fsl(X)}))
        sql = f"SELECT sum(tsvq_encode('bench{dim}', 'full', vector)::BIGINT) FROM staged_other"
        pair = {"kernel": lambda t=t_dim, X=X: encode_greedy(t, X), "sql_fixed": q(sql)}
        assert pair["sql_fixed"]() == int(encode_greedy(t_dim, X).sum())
        con.con.unregister("staged_other")
        if len(X) < 4 * 2048:  # one or two UDF calls: the query's fixed cost dominates
            res["other_widths"][str(dim)] = {"frames": len(X), "codes_equal": True}
            continue
        con.register("staged_other", pa.table({"vector": fsl(X)}))
        r = interleaved(pair, reps)
        res["other_widths"][str(dim)] = {
            "frames": len(X),
            "kernel_frames_per_s": len(X) / statistics.median(r["kernel"]),
            "udf_frames_per_s": len(X) / statistics.median(r["sql_fixed"]),
            "udf_overhead": paired(r, "sql_fixed", "kernel"),
            "codes_equal": True,
        }
        con.con.unregister("staged_other")
    res["goals_met"] = {
        "greedy_frames_per_s": res["sql_fixed"]["frames_per_s"] >= GOALS["greedy_frames_per_s"],
        "udf_overhead": res["udf_overhead"] <= GOALS["udf_overhead"],
    }
    return res


def bench_full(tree, X32, reps):
    sub = X32[:: max(1, len(X32) // 20000)]
    _, f_med, f_runs = timed(lambda: encode_full(tree, X32, 12), reps)
    naive_codes, n_med, n_runs = timed(lambda: naive_full(tree, sub, 12), reps)
    # float64 argmin and our exact search may pick different codewords only on exact ties.
    agree = float(np.mean(naive_codes == encode_full(tree, sub, 12)))
    log(f"full L12: ours {len(X32) / f_med:,.0f}/s, naive {len(sub) / n_med:,.0f}/s")
    return {
        "ours_frames_per_s": len(X32) / f_med,
        "naive_frames_per_s": len(sub) / n_med,
        "speedup": (len(X32) / f_med) / (len(sub) / n_med),
        "naive_subset": len(sub),
        "naive_agreement": agree,
        "ours_runs_s": f_runs,
        "naive_runs_s": n_runs,
    }


def bench_levels(tree, X32):
    per_level = []
    deep = encode_greedy(tree, X32)
    for level in range(1, 14):
        g = deep >> (13 - level)
        f = encode_full(tree, X32, level)
        per_level.append(
            {
                "level": level,
                "disagree": float(np.mean(g != f)),
                "qerr_greedy": quantization_error(tree, X32, g, level),
                "qerr_full": quantization_error(tree, X32, f, level),
            }
        )
    return per_level


# -- report ------------------------------------------------------------------------------


def print_udf(u, n, dim):
    print(f"\ngreedy level 13 on {n:,} {dim}-d frames, one thread, median of reps")
    print(
        f"{'variant':28s} {'frames/s':>12s} {'ms':>8s} {'x kernel':>9s} {'cpu ms':>8s} "
        f"{'x kernel':>9s}"
    )
    for name, v in u.items():
        if isinstance(v, dict) and "frames_per_s" in v and "runs_s" in v:
            print(
                f"{name:28s} {v['frames_per_s']:12,.0f} {1e3 * v['median_s']:8.1f} "
                f"{v['vs_kernel']:9.2f} {1e3 * v['cpu_median_s']:8.1f} "
                f"{v['vs_kernel_cpu']:9.2f}  {VARIANTS[name]}"
            )
    for key, what in (("", "wall"), ("_cpu", "CPU")):
        print(
            f"{what}: UDF overhead (sql_fixed / kernel) {u['udf_overhead' + key]:.2f}x; before "
            f"(sql_before / kernel_before) {u['udf_overhead_before' + key]:.2f}x; sql_fixed "
            f"{u['speedup_vs_before' + key]:.2f}x faster than sql_before, kernel "
            f"{u['kernel_speedup_vs_before' + key]:.2f}x faster than kernel_before"
        )
    print(
        "where sql_fixed's CPU time goes (ms): "
        + ", ".join(f"{k} {v:.1f}" for k, v in u["profile_cpu_ms"].items())
    )
    print(
        "CPU ms by code level (kernel / sql / sql - kernel): "
        + ", ".join(
            f"{lv}: {v['kernel']:.1f} / {v['sql']:.1f} / {v['sql_minus_kernel']:.1f}"
            for lv, v in u["overhead_by_level_cpu_ms"].items()
        )
    )
    print(f"rows per UDF call: {u['rows_per_udf_call']}; goals met: {u['goals_met']}")
    for dim, v in u["other_widths"].items():
        if "udf_overhead" not in v:
            print(f"{dim}-d ({v['frames']:,} BVH frames): codes equal; too few frames to time")
            continue
        print(
            f"{dim}-d ({v['frames']:,} BVH frames): kernel {v['kernel_frames_per_s']:,.0f}/s, "
            f"UDF {v['udf_frames_per_s']:,.0f}/s, overhead {v['udf_overhead']:.2f}x"
        )


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--representation", default="raw")
    ap.add_argument("--sections", default=",".join(SECTIONS))
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "encode.json"))
    args = ap.parse_args()
    rep = Representation.parse(args.representation)
    sections = set(args.sections.split(","))

    tmp = tempfile.TemporaryDirectory()
    con = mocapdb.connect(Path(tmp.name) / "bench.duckdb")
    log("ingesting ...")
    ingest(con, [args.data])
    train_ids = {r[0] for r in con.execute(TRAIN).fetchall()}
    by_width, train_blocks = {}, []
    for clip_id, X, _ in iter_clip_features(con, None, rep):
        by_width.setdefault(X.shape[1], []).append(X)
        if clip_id in train_ids:
            train_blocks.append(X)
    dim = max(by_width, key=lambda d: sum(len(x) for x in by_width[d]))
    X_all = np.concatenate(by_width.pop(dim))
    others = {d: np.ascontiguousarray(np.concatenate(b), np.float32) for d, b in by_width.items()}
    X_train = np.concatenate(train_blocks)
    log(
        f"features: all {X_all.shape}, HDM05 train {X_train.shape}, other widths "
        f"{ {d: len(x) for d, x in others.items()} }"
    )
    res = {
        "environment": environment(),
        "representation": str(rep),
        "n_all": len(X_all),
        "n_train": len(X_train),
        "dim": dim,
        "other_widths": {str(d): len(x) for d, x in others.items()},
        "reps": args.reps,
        "goals": GOALS,
    }
    if "fit" in sections:
        res["fit_depth13"] = bench_fit(X_train, X_all, args.reps)
    tree = fit_tsvq(X_all, 13, subsample=4, random_state=0)
    store_codebooks(con, set_row("bench", rep, len(X_all)), {"full": tree})
    X32 = np.ascontiguousarray(X_all, dtype=np.float32)
    if "udf" in sections:
        res["greedy_l13"] = bench_udf(con, tree, X32, others, args.reps)
    if "full" in sections:
        res["full_l12"] = bench_full(tree, X32, args.reps)
    if "levels" in sections:
        res["greedy_vs_full"] = bench_levels(tree, X32)

    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2))
    print(f"\nTSVQ on the real corpus ({res['representation']}, {dim}-d), median of {args.reps}")
    if "fit_depth13" in res:
        print(f"{'fit to level 13':34s} {'frames':>8s} {'seconds':>8s} {'qerr L13':>10s}")
        for k, v in res["fit_depth13"].items():
            print(f"{k:34s} {v['frames']:8d} {v['median_s']:8.2f} {v['qerr_l13']:10.1f}")
    if "greedy_l13" in res:
        print_udf(res["greedy_l13"], len(X32), dim)
    if "full_l12" in res:
        f = res["full_l12"]
        print(
            f"\nfull search L12: ours {f['ours_frames_per_s']:,.0f} frames/s, prototype method "
            f"{f['naive_frames_per_s']:,.0f} frames/s ({f['speedup']:.1f}x)"
        )
    if "greedy_vs_full" in res:
        print(f"\n{'level':>5s} {'disagree':>9s} {'qerr greedy':>12s} {'qerr full':>10s}")
        for r in res["greedy_vs_full"]:
            print(
                f"{r['level']:5d} {r['disagree']:9.1%} {r['qerr_greedy']:12.1f} "
                f"{r['qerr_full']:10.1f}"
            )
    print(f"wrote {args.out}")
    con.close()
    tmp.cleanup()


if __name__ == "__main__":
    main()
