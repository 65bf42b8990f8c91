"""Microseconds per string pair of the suffix-array similarity kernels.

Compares, on the same synthetic motion strings, the pairwise reference
(:func:`similarity`: one suffix sort of ``S1 # S2 $`` per pair), one query against many
strings (:func:`similarity_many`: one generalized suffix sort per query) and test-by-train
matrices (:func:`similarity_matrix`: one generalized suffix sort for all pairs, its per-query
sweep compiled), beside the same sweep in numpy as it was before (``previous_similarity.py``)
and the paper's reported 0.5 ms per pair (Core 2 Duo T6500, Section III-C).

The strings look like real ones: run-collapsed code sequences of 50-600 symbols, each made of
chunks (5-40 symbols) copied from its class's prototype (sometimes from another class's),
with a few substituted symbols.  Scenarios vary the alphabet and how concentrated the use of
codewords is; the share of suffixes a query has to sweep ("swept") is what drives the cost.

Example:
    python bench/similarity_kernel.py --n-queries 100 --n-strings 1000 --out /tmp/sim.json
"""

from __future__ import annotations

import os

# libdivsufsort is built with OpenMP: on a busy machine its threads spin-wait for a core and
# one suffix sort of a pair takes 5-30 ms instead of 0.25 ms.  Must be set before the
# library loads; export OMP_NUM_THREADS to override.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from common import environment  # noqa: E402  (bench/common.py)
from previous_similarity import numpy_matrix  # noqa: E402  (the same run's baseline)
from synthetic import chunk_mosaic  # noqa: E402

from mocapdb.kernels import similarity as sim  # noqa: E402

PAPER_US_PER_PAIR = 500.0

SCENARIOS = {
    # name: (alphabet, zipf exponent for the prototypes' symbols or None for uniform)
    "pool-8192": (8192, None),
    "pool-4096-zipf": (4096, 1.1),
    "dense-64 (worst case)": (64, None),
    # The improved model's string term: level-3 codes, 8 codewords.
    "level-3 (8 codewords)": (8, None),
}


def motion_strings(n, alphabet, rng, *, zipf=None, n_classes=10, proto_len=700, noise=0.05):
    """Synthetic run-collapsed motion strings.

    Returns
    -------
    list of ndarray of int64, each of shape (50..600,)
    """
    if zipf is None:
        weights = np.full(alphabet, 1.0 / alphabet)
    else:
        # A few codewords (rest poses) are everywhere, most are rare.
        weights = 1.0 / np.arange(1, alphabet + 1) ** zipf
        weights /= weights.sum()
        weights = weights[rng.permutation(alphabet)]
    protos = []
    for _ in range(n_classes):
        p = rng.choice(alphabet, size=proto_len, p=weights)
        protos.append(p[np.r_[True, p[1:] != p[:-1]]])
    out = []
    for _ in range(n):
        length = int(rng.integers(50, 601))
        cls = int(rng.integers(n_classes))
        s = chunk_mosaic(
            protos,
            length,
            cls,
            rng,
            pad=20,
            noise=noise,
            draw=lambda k: rng.choice(alphabet, size=k, p=weights),
        )
        s = s[np.r_[True, s[1:] != s[:-1]]]
        out.append(s[:length].astype(np.int64))
    return out


def best_of(repeats, fn):
    """Smallest wall and CPU times of ``repeats`` calls, and the last result.

    The machine is shared: the smallest wall time is the least disturbed run, and the CPU
    time of the process shows how much of a slow run was waiting for a core.
    """
    wall, cpu, result = float("inf"), float("inf"), None
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        result = fn()
        wall = min(wall, time.perf_counter() - start)
        cpu = min(cpu, time.process_time() - start_cpu)
    return (wall, cpu), result


def swept_share(queries, strings):
    """Mean share of generalized-suffix-array ranks a query sweeps (its symbols' buckets)."""
    ix = sim._build_index(queries + strings)
    shares = []
    for q in range(len(queries)):
        start, f = int(ix.starts[q]), int(ix.lengths[q])
        symbols = np.unique(ix.text[start : start + f])
        shares.append((ix.bucket[symbols + 1] - ix.bucket[symbols]).sum() / ix.text.size)
    return float(np.mean(shares))


def run_scenario(name, alphabet, zipf, args, rng):
    # One collection, so that test and training strings share prototypes and codewords.
    both = motion_strings(args.n_queries + args.n_strings, alphabet, rng, zipf=zipf)
    queries, strings = both[: args.n_queries], both[args.n_queries :]
    n_pairs = len(queries) * len(strings)
    rows = []

    sample = [(i % len(queries), i % len(strings)) for i in range(args.n_pairwise)]
    secs, ref = best_of(
        args.repeats, lambda: [sim.similarity(queries[i], strings[j]) for i, j in sample]
    )
    rows.append(("similarity (pairwise)", len(sample), secs))

    secs, many = best_of(args.repeats, lambda: sim.similarity_many(queries[0], strings))
    rows.append(("similarity_many (1 x n)", len(strings), secs))

    secs, mat = best_of(args.repeats, lambda: sim.similarity_matrix(queries, strings))
    rows.append((f"similarity_matrix ({len(queries)} x {len(strings)})", n_pairs, secs))
    secs, before = best_of(args.repeats, lambda: numpy_matrix(queries, strings))
    rows.append(("  the numpy sweep before it", n_pairs, secs))

    # The paper's protocol: 278 clips, 5-fold cross-validation; every fold's test x train
    # block is a slice of the collection's all-pairs matrix.
    clips = strings[: args.n_clips]
    secs, _ = best_of(args.repeats, lambda: sim.similarity_matrix(clips))
    rows.append((f"similarity_matrix ({len(clips)} x itself)", len(clips) ** 2, secs))

    exact = all(
        (mat.l[i, j], mat.t[i, j]) == (r.l, r.t) for (i, j), r in zip(sample, ref, strict=True)
    ) and bool(np.array_equal(many.t, mat.t[0]) and np.array_equal(many.l, mat.l[0]))
    exact = exact and bool(np.array_equal(before[0], mat.l) and np.array_equal(before[1], mat.t))
    lengths = np.array([s.size for s in queries + strings])
    return {
        "scenario": name,
        "alphabet": alphabet,
        "zipf": zipf,
        "mean_length": float(lengths.mean()),
        "swept_share": swept_share(queries, strings),
        "swept_share_itself": swept_share(clips, []),
        "batched_equals_pairwise": exact,
        "mean_l": float(mat.l.mean()),
        "mean_t": float(mat.t.mean()),
        "max_srp": float(mat.srp.max()),
        "kernels": [
            {
                "kernel": k,
                "pairs": p,
                "seconds": wall,
                "cpu_seconds": cpu,
                "us_per_pair": wall / p * 1e6,
                "cpu_us_per_pair": cpu / p * 1e6,
            }
            for k, p, (wall, cpu) in rows
        ],
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-queries", type=int, default=100, help="test strings (rows)")
    parser.add_argument("--n-strings", type=int, default=1000, help="training strings (columns)")
    parser.add_argument("--n-pairwise", type=int, default=100, help="pairs for the reference")
    parser.add_argument("--n-clips", type=int, default=278, help="collection for all pairs")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    parser.add_argument("--random-state", type=int, default=0)
    parser.add_argument(
        "--out", type=Path, default=Path("bench/results/similarity_kernel.json"), help="JSON file"
    )
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.random_state)

    results = [run_scenario(name, a, z, args, rng) for name, (a, z) in SCENARIOS.items()]

    print(f"{'scenario':24} {'kernel':34} {'pairs':>8} {'us/pair':>9} {'cpu us':>9}")
    for res in results:
        for k in res["kernels"]:
            print(
                f"{res['scenario']:24} {k['kernel']:34} {k['pairs']:8d} "
                f"{k['us_per_pair']:9.2f} {k['cpu_us_per_pair']:9.2f}"
            )
        print(
            f"{'':24} mean length {res['mean_length']:.0f}, swept {res['swept_share']:.1%} "
            f"({res['swept_share_itself']:.1%} itself), "
            f"batched == pairwise: {res['batched_equals_pairwise']}"
        )
    print(
        f"{'paper (T6500, 2014)':24} {'suffix array per pair':34} {'':8} {PAPER_US_PER_PAIR:9.2f}"
    )

    report = {
        "benchmark": "similarity_kernel",
        "paper_us_per_pair": PAPER_US_PER_PAIR,
        "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "environment": environment(),
        "scenarios": results,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
