"""Build time and query latency of sub-clip retrieval over one generalized suffix array.

A realistic corpus of 392 run-collapsed motion strings (50-600 symbols, 8192 codewords,
built from chunks of shared prototypes so that real matches exist) is replicated x4, x16
and x64 as synthetic copies with 10% of their symbols replaced.  Queries are 300-symbol
ranges of the original clips, cut by frames with :func:`query_from_frames`, with 5% of
their symbols replaced, searched with the source clip excluded.  At every scale the table
gives the build time (``SubclipIndex.build``; ``add`` of one clip is a rebuild and costs the
same), the load time of a stored index (``from_arrays``), the median number of corpus
occurrences of a query's 3-grams (what a full search enumerates), and the median and 90th
percentile query latency: every match with ``min_length`` 3 (the default) as a list of
``Match`` and as arrays (``search_arrays``), every match with ``min_length`` 8, and the 10
longest (``limit=10``), with the median number of matches returned.  A full search grows
with its output, which grows with the corpus here (every copy of a clip matches); the
``limit`` search does not.

The peer is the approach the index replaces: one comparison per (query, clip) pair, here
the fastest numpy form of it (an equality matrix per clip, maximal matches read off its
diagonals).  It runs on fewer queries and scales only; both must agree on the longest
match of every query.

Example:
    python bench/subclip.py --scales 1,4,16,64 --n-queries 50 --out /tmp/subclip.json
"""

from __future__ import annotations

import os

# libdivsufsort is built with OpenMP: on a busy machine its threads spin-wait for a core.
# Must be set before the library loads; export OMP_NUM_THREADS to override.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from common import environment  # noqa: E402  (bench/common.py)
from synthetic import chunk_mosaic  # noqa: E402

from mocapdb.kernels.subclip import SubclipIndex, query_from_frames  # noqa: E402

ALPHABET = 8192


def collapse(s):
    """Drop symbols equal to their predecessor (a motion string has no repeated neighbours)."""
    return s[np.r_[True, s[1:] != s[:-1]]] if s.size else s


def with_runs(symbols, rng):
    """A (symbols, run_starts, run_lengths) triple; runs of 1-9 frames, mostly short."""
    lengths = 1 + np.minimum(rng.geometric(0.35, size=symbols.size) - 1, 8)
    return symbols, 1 + np.cumsum(lengths) - lengths, lengths


def base_corpus(n_clips, rng, *, n_classes=12, proto_len=700, noise=0.05):
    """``n_clips`` motion strings of 50-600 symbols made of chunks of shared prototypes."""
    protos = [collapse(rng.integers(0, ALPHABET, size=proto_len)) for _ in range(n_classes)]
    clips = {}
    for c in range(n_clips):
        length = int(rng.integers(50, 601))
        own = int(rng.integers(n_classes))
        s = chunk_mosaic(
            protos,
            length,
            own,
            rng,
            pad=40,
            noise=noise,
            draw=lambda k: rng.integers(0, ALPHABET, size=k),
        )
        clips[f"c{c:03d}"] = with_runs(collapse(s)[:length], rng)
    return clips


def perturb(symbols, share, rng):
    out = symbols.copy()
    hit = rng.random(out.size) < share
    out[hit] = rng.integers(0, ALPHABET, size=int(hit.sum()))
    return out


def replicate(base, factor, rng, *, share=0.10):
    """``base`` plus ``factor - 1`` perturbed copies of every clip (same runs and frames)."""
    corpus = dict(base)
    for r in range(1, factor):
        for cid, (s, starts, lengths) in base.items():
            corpus[f"{cid}x{r}"] = (perturb(s, share, rng), starts, lengths)
    return corpus


def make_queries(base, n, rng, *, size=300, share=0.05):
    """(clip id, query symbols) pairs: ``size``-run ranges of long clips, cut by frames."""
    long = [cid for cid, (s, _, _) in base.items() if s.size >= size]
    out = []
    for _ in range(n):
        cid = long[int(rng.integers(len(long)))]
        s, starts, lengths = base[cid]
        first = int(rng.integers(0, s.size - size + 1))
        last = first + size - 1
        q = query_from_frames(
            s, starts, lengths, int(starts[first]), int(starts[last] + lengths[last] - 1)
        )
        out.append((cid, perturb(q, share, rng)))
    return out


def pairwise_longest(corpus, query, min_length, exclude):
    """Longest maximal match and number of maximal matches, one clip at a time (the peer)."""
    best, count = 0, 0
    for cid, (s, _, _) in corpus.items():
        if cid == exclude or s.size == 0:
            continue
        eq = query[:, None] == s[None, :]
        before = np.zeros_like(eq)
        before[1:, 1:] = eq[:-1, :-1]
        after = np.zeros_like(eq)
        after[:-1, :-1] = eq[1:, 1:]
        si, sj = np.nonzero(eq & ~before)
        ei, ej = np.nonzero(eq & ~after)
        # Starts and ends pair up in order along each diagonal.
        a, b = np.lexsort((si, sj - si)), np.lexsort((ei, ej - ei))
        n = ei[b] - si[a] + 1
        n = n[n >= min_length]
        count += n.size
        best = max(best, int(n.max(initial=0)))
    return best, count


def gram_occurrences(corpus, queries, size=3):
    """Corpus occurrences of each query's ``size``-grams: the pairs a full search visits."""

    def grams(s):
        if s.size < size:
            return np.zeros(0, dtype=np.int64)
        windows = np.lib.stride_tricks.sliding_window_view(s.astype(np.int64), size)
        return windows @ (ALPHABET ** np.arange(size - 1, -1, -1))

    keys, counts = np.unique(
        np.concatenate([grams(s) for s, _, _ in corpus.values()]), return_counts=True
    )
    out = []
    for _, q in queries:
        g = grams(q)
        i = np.minimum(np.searchsorted(keys, g), keys.size - 1)
        out.append(int(np.where(keys[i] == g, counts[i], 0).sum()))
    return out


def timed(fn):
    start, start_cpu = time.perf_counter(), time.process_time()
    result = fn()
    return time.perf_counter() - start, time.process_time() - start_cpu, result


def run_scale(factor, base, queries, args, rng):
    corpus = replicate(base, factor, rng)
    builds = [timed(lambda: SubclipIndex.build(corpus)) for _ in range(args.repeats)]
    index = builds[-1][2]
    arrays = index.to_arrays()
    load_s, _, _ = timed(lambda: SubclipIndex.from_arrays(arrays))
    first_id = next(iter(base))
    rest = {k: v for k, v in corpus.items() if k != first_id}
    small = SubclipIndex.build(rest)
    add_s, _, _ = timed(lambda: small.add({first_id: corpus[first_id]}))
    row = {
        "scale": factor,
        "n_clips": index.n_clips,
        "n_symbols": len(index),
        "index_mb": sum(a.nbytes for a in arrays.values()) / 2**20,
        "build_s": min(b[0] for b in builds),
        "build_cpu_s": min(b[1] for b in builds),
        "add_one_clip_s": add_s,
        "from_arrays_s": load_s,
        "search": {},
    }
    cases = {
        "m3": dict(min_length=3),
        "m8": dict(min_length=8),
        "m3_top10": dict(min_length=3, limit=10),
        "m3_arrays": dict(min_length=3, arrays=True),
    }
    kept = {}
    for name, case in cases.items():
        kwargs = {k: v for k, v in case.items() if k != "arrays"}
        fn = index.search_arrays if case.get("arrays") else index.search
        wall, cpu, found, longest = [], [], [], []
        for cid, q in queries:
            w, c, res = timed(partial(fn, q, exclude_clip=cid, **kwargs))
            wall.append(w)
            cpu.append(c)
            found.append(len(res))
            # Results are longest first, as a list of Match or as Matches arrays.
            longest.append(
                int(res.length[0] if case.get("arrays") else res[0].length) if len(res) else 0
            )
            kept.setdefault(name, []).append(res)
        row["search"][name] = {
            **kwargs,
            "median_ms": 1e3 * float(np.median(wall)),
            "p90_ms": 1e3 * float(np.percentile(wall, 90)),
            "median_cpu_ms": 1e3 * float(np.median(cpu)),
            "median_matches": float(np.median(found)),
            "median_longest": float(np.median(longest)),
        }
        if name == "m3":
            longest3 = longest
    # The limit search stops early; it must still return the head of the full result.
    row["top10_is_head_of_full"] = all(
        top == full[:10] for top, full in zip(kept["m3_top10"], kept["m3"], strict=True)
    )
    row["median_3gram_occurrences"] = float(np.median(gram_occurrences(corpus, queries)))
    if factor in args.peer_scales:
        peer = queries[: args.peer_queries]
        times, agree = [], True
        for (cid, q), mine in zip(peer, longest3, strict=False):
            w, _, (best, _) = timed(partial(pairwise_longest, corpus, q, 3, cid))
            times.append(w)
            agree &= best == mine
        row["peer_pairwise"] = {
            "queries": len(peer),
            "median_ms": 1e3 * float(np.median(times)),
            "longest_agrees": bool(agree),
        }
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-clips", type=int, default=392, help="clips of the x1 corpus")
    parser.add_argument("--scales", default="1,4,16,64", help="replication factors")
    parser.add_argument("--n-queries", type=int, default=50, help="queries per scale")
    parser.add_argument("--peer-scales", default="1,4", help="scales where the peer runs")
    parser.add_argument("--peer-queries", type=int, default=10, help="queries for the peer")
    parser.add_argument("--repeats", type=int, default=3, help="builds per scale (best kept)")
    parser.add_argument("--random-state", type=int, default=0)
    parser.add_argument(
        "--out", type=Path, default=Path("bench/results/subclip.json"), help="JSON file"
    )
    args = parser.parse_args(argv)
    args.scales = [int(x) for x in args.scales.split(",")]
    args.peer_scales = [int(x) for x in args.peer_scales.split(",") if x]
    rng = np.random.default_rng(args.random_state)
    base = base_corpus(args.n_clips, rng)
    queries = make_queries(base, args.n_queries, rng)
    rows = [run_scale(f, base, queries, args, rng) for f in args.scales]

    print(
        f"{'scale':>5} {'clips':>6} {'symbols':>9} {'MB':>6} {'build s':>8} {'load s':>7} "
        f"{'3-grams':>8} {'m=3 ms':>7} {'p90':>6} {'matches':>8} {'arrays':>7} "
        f"{'m=8 ms':>7} {'matches':>8} {'top10 ms':>8} {'p90':>6} {'peer ms':>8}"
    )
    for r in rows:
        s3, s8, top, arr = (r["search"][k] for k in ("m3", "m8", "m3_top10", "m3_arrays"))
        peer = r.get("peer_pairwise")
        print(
            f"{r['scale']:>5} {r['n_clips']:6d} {r['n_symbols']:9d} {r['index_mb']:6.1f} "
            f"{r['build_s']:8.3f} {r['from_arrays_s']:7.3f} "
            f"{r['median_3gram_occurrences']:8.0f} {s3['median_ms']:7.2f} {s3['p90_ms']:6.2f} "
            f"{s3['median_matches']:8.0f} {arr['median_ms']:7.2f} {s8['median_ms']:7.2f} "
            f"{s8['median_matches']:8.0f} {top['median_ms']:8.2f} {top['p90_ms']:6.2f} "
            + (f"{peer['median_ms']:8.1f}" if peer else f"{'-':>8}")
        )
    if len(rows) > 1:
        lo, hi = rows[0], rows[-1]
        for name in ("m3", "m3_top10"):
            ratio = hi["search"][name]["median_ms"] / lo["search"][name]["median_ms"]
            growth = np.log(ratio) / np.log(hi["n_symbols"] / lo["n_symbols"])
            print(
                f"median latency ({name}) grows as N^{growth:.2f} "
                f"from x{lo['scale']} to x{hi['scale']}"
            )
    agree = [r["peer_pairwise"]["longest_agrees"] for r in rows if "peer_pairwise" in r]
    print(f"peer agrees on every longest match: {all(agree)}")
    heads = all(r["top10_is_head_of_full"] for r in rows)
    print(f"limit=10 returns the head of the full result: {heads}")

    report = {
        "benchmark": "subclip",
        "args": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
        "environment": environment(),
        "scales": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
