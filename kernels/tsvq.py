"""Tree-structured vector quantization (TSVQ): fit a balanced binary codebook tree, encode.

The tree is grown level by level with the Generalized Lloyd Algorithm (Kadu & Kuo 2014,
Sec. III-A): every node of level ``n`` is split into two children, and the two children are
refined by Lloyd iterations on the vectors that reached that node only. Level ``n`` holds
``2**n`` codewords; the children of node ``i`` are ``2*i`` and ``2*i + 1`` (heap numbering),
so a greedy code at level ``n`` is the level ``n + 1`` code shifted right by one bit.

All nodes of a level are processed at once: one pass over the training vectors per Lloyd
step decides each vector's side of its own node's plane, and the vectors that changed child
update their nodes' running sums. A level's iterations and the descent are compiled loops
(:mod:`mocapdb.kernels.tsvq_loops`), which share the one dot product that makes every
decision and the one function that draws the planes.

numpy and numba only: this module imports neither duckdb nor scikit-learn. Every error is a
``ValueError`` naming the parameter, the constraint and the value.

Degenerate cases, so that every level is complete and every centroid finite:

- a node with fewer than 2 distinct vectors (0, 1, or all equal) gets two exact copies of its
  centroid; the copies make ``x . (b - a) > t`` false for every ``x``, so its vectors all go to
  the first child ``2*i`` and the second child counts 0;
- a child left empty by a Lloyd step of a node that does have 2 distinct vectors is re-seeded
  at the node's vector farthest from the other child's centroid (it cannot equal that
  centroid); if it is still empty after the last step it keeps that seed with count 0.

Examples
--------
>>> import numpy as np
>>> X = np.random.default_rng(0).normal(size=(1000, 4))
>>> tree = fit_tsvq(X, depth=3, random_state=0)
>>> codes = encode_greedy(tree, X)
>>> bool(codes.max() < 8) and bool((encode_greedy(tree, X, level=2) == codes >> 1).all())
True
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field

import numpy as np

from mocapdb.kernels.tsvq_loops import descend, grow_level, plane_sides, sibling_planes_of

__all__ = [
    "TSVQTree",
    "encode_full",
    "encode_greedy",
    "fit_tsvq",
    "quantization_error",
]

# A split moves the two children off the parent by a fraction of the per-dimension std, plus
# an absolute floor so that a node whose spread rounds to 0 in some dimension still gets a
# non-zero split direction (tsvq_loops._SPLIT_FACTOR, _SPLIT_FLOOR). With a symmetric +-delta
# the first Lloyd partition is the hyperplane through the mean orthogonal to delta, whatever
# the scale, so the scale only has to be small and representable.
# Rows per block in the quantization error.
_GREEDY_ROWS = 16384
# Target size of one (rows x codewords) float32 score block in the full search (16 MB):
# fewer, larger matrix products lose less to BLAS thread start-up, which matters most when
# the cores are shared (measured: 1024 rows at 4096 codewords beat 256 by 10-20%).
_FULL_BLOCK_ELEMS = 1 << 22
# Codes must fit a 32-bit unsigned integer column.
_MAX_DEPTH = 31


@dataclass(frozen=True, eq=False)
class TSVQTree:
    """A fitted TSVQ codebook tree: one codebook per level, level 0 being the root.

    Parameters
    ----------
    centroids : sequence of array-like, length ``depth + 1``
        ``centroids[n]`` has shape ``(2**n, dim)``; stored as read-only float32, so a tree
        saved to a ``FLOAT[]`` column and loaded back encodes identically.
    counts : sequence of array-like, length ``depth + 1``
        ``counts[n]`` has shape ``(2**n,)``: how many training vectors the fit assigned to each
        node: exactly the level's greedy codes of the (subsampled) training vectors.

    Attributes
    ----------
    depth : int
        Deepest level.
    dim : int
        Vector dimension ``d``.
    """

    centroids: tuple[np.ndarray, ...]
    counts: tuple[np.ndarray, ...]
    depth: int = field(init=False)
    dim: int = field(init=False)
    # Greedy decision planes, per level 0..depth-1: (w, t) with w = c[2i+1] - c[2i] and
    # t = midpoint . w, both relative to the root centroid. Derived, never stored.
    _planes: tuple[tuple[np.ndarray, np.ndarray], ...] = field(init=False, repr=False)
    # The same planes stacked in heap order (level l's node i is row 2**l - 1 + i), for the
    # compiled descent: (W (2**depth - 1, dim) float32, t (2**depth - 1,) float32).
    _heap: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False)
    # Full-search codebooks by level, built on first use (a UDF encodes batch after batch).
    _full: dict = field(init=False, repr=False)

    def __post_init__(self):
        if len(self.centroids) != len(self.counts):
            raise ValueError(
                f"'centroids' and 'counts' must have one entry per level "
                f"(got {len(self.centroids)} and {len(self.counts)})"
            )
        depth = len(self.centroids) - 1
        if not 1 <= depth <= _MAX_DEPTH:
            raise ValueError(
                f"'centroids' must hold levels 0..depth with 1 <= depth <= {_MAX_DEPTH} "
                f"(got {len(self.centroids)} levels)"
            )
        cents, cnts = [], []
        for n, (c, k) in enumerate(zip(self.centroids, self.counts, strict=True)):
            c = np.array(c, dtype=np.float32, order="C")
            k = np.array(k, dtype=np.int64)
            dim = cents[0].shape[1] if cents else (c.shape[1] if c.ndim == 2 else -1)
            if c.shape != (2**n, dim) or dim < 1:
                raise ValueError(
                    f"'centroids' level {n} must have shape ({2**n}, d) with the same d >= 1 "
                    f"on every level (got {c.shape})"
                )
            if k.shape != (2**n,) or (k < 0).any():
                raise ValueError(
                    f"'counts' level {n} must be {2**n} non-negative ints (got shape {k.shape})"
                )
            if not np.isfinite(c).all():
                raise ValueError(f"'centroids' level {n} must be finite (got NaN or inf)")
            c.setflags(write=False)
            k.setflags(write=False)
            cents.append(c)
            cnts.append(k)
        origin = cents[0][0]
        planes = tuple(sibling_planes_of(cents[n + 1], origin) for n in range(depth))
        object.__setattr__(self, "centroids", tuple(cents))
        object.__setattr__(self, "counts", tuple(cnts))
        object.__setattr__(self, "depth", depth)
        object.__setattr__(self, "dim", cents[0].shape[1])
        object.__setattr__(self, "_planes", planes)
        heap_w = np.ascontiguousarray(np.concatenate([w for w, _ in planes]))
        object.__setattr__(self, "_heap", (heap_w, np.concatenate([t for _, t in planes])))
        object.__setattr__(self, "_full", {})

    def __repr__(self) -> str:
        return f"TSVQTree(depth={self.depth}, dim={self.dim}, n_train={int(self.counts[0][0])})"

    def codebook(self, level: int) -> np.ndarray:
        """Return the level-``level`` codewords, shape ``(2**level, dim)``, float32."""
        return self.centroids[_check_level(self, level)]

    def to_rows(self) -> dict[str, np.ndarray]:
        """Flatten the tree to one row per node, for a ``codebooks`` table.

        Returns
        -------
        dict
            ``level`` (N,) int64, ``node`` (N,) int64, ``centroid`` (N, dim) float32 and
            ``n_vectors`` (N,) int64 with ``N = 2**(depth + 1) - 1``, ordered by level then
            node. ``TSVQTree.from_rows(**tree.to_rows())`` gives the tree back.
        """
        levels = np.arange(self.depth + 1)
        return {
            "level": np.repeat(levels, 2**levels).astype(np.int64),
            "node": np.concatenate([np.arange(2**n, dtype=np.int64) for n in levels]),
            "centroid": np.concatenate(self.centroids),
            "n_vectors": np.concatenate(self.counts),
        }

    @classmethod
    def from_rows(cls, level, node, centroid, n_vectors) -> TSVQTree:
        """Rebuild a tree from rows as written by :meth:`to_rows`, in any order.

        Parameters
        ----------
        level, node, n_vectors : array-like of int, shape (N,)
        centroid : array-like, shape (N, dim), or a sequence of N vectors of length dim
            (as a ``FLOAT[]`` column comes back from a query).

        Raises
        ------
        ValueError
            If the rows are not exactly one complete tree.
        """
        level = np.asarray(level, dtype=np.int64).ravel()
        node = np.asarray(node, dtype=np.int64).ravel()
        n_vectors = np.asarray(n_vectors, dtype=np.int64).ravel()
        if isinstance(centroid, np.ndarray) and centroid.ndim == 2:
            centroid = centroid.astype(np.float32, copy=False)
        else:
            vectors = [np.asarray(v, dtype=np.float32) for v in centroid]
            if len({v.shape for v in vectors}) > 1:
                raise ValueError("'centroid' vectors must all have the same length")
            centroid = np.stack(vectors) if vectors else np.empty((0, 0), np.float32)
        n = len(level)
        if not (len(node) == len(n_vectors) == len(centroid) == n):
            raise ValueError(
                f"'level', 'node', 'centroid' and 'n_vectors' must have the same length "
                f"(got {n}, {len(node)}, {len(centroid)}, {len(n_vectors)})"
            )
        depth = int(np.log2(n + 1)) - 1 if n else -1
        levels = np.arange(depth + 1)
        want_level = np.repeat(levels, 2**levels)
        want_node = np.concatenate([np.arange(2**k) for k in levels]) if n else node
        order = np.lexsort((node, level))
        if len(want_level) != n or not (
            np.array_equal(level[order], want_level) and np.array_equal(node[order], want_node)
        ):
            raise ValueError(
                f"rows must form one complete tree: levels 0..D, level l holding nodes "
                f"0..2**l-1 exactly once (got {n} rows)"
            )
        bounds = 2 ** np.arange(depth + 2) - 1
        cents = [centroid[order[a:b]] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        cnts = [n_vectors[order[a:b]] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        return cls(tuple(cents), tuple(cnts))


def fit_tsvq(
    X,
    depth: int,
    *,
    n_iter: int = 20,
    tol: float = 1e-4,
    subsample: int = 1,
    random_state=None,
) -> TSVQTree:
    """Grow a balanced TSVQ tree with the Generalized Lloyd Algorithm.

    Parameters
    ----------
    X : array-like, shape (n, d)
        Training vectors; converted to float32 (the precision the tree stores and encodes in).
    depth : int
        Deepest level, ``1 <= depth <= 31``; level ``depth`` has ``2**depth`` codewords.
    n_iter : int, default 20
        Maximum Lloyd iterations per level.
    tol : float, default 1e-4
        A level stops early when no vector changes child, or when an iteration lowers the
        level's total squared error by less than ``tol`` times its previous value.
    subsample : int, default 1
        Fit on every ``subsample``-th row of ``X`` only.
    random_state : None, int or numpy.random.Generator
        Seeds the random signs of the split directions; an int gives a deterministic tree.

    Returns
    -------
    TSVQTree

    Examples
    --------
    >>> X = np.random.default_rng(1).normal(size=(500, 3))
    >>> tree = fit_tsvq(X, depth=4, random_state=0)
    >>> [c.shape for c in tree.centroids][-1], int(tree.counts[4].sum())
    ((16, 3), 500)
    """
    depth = _check_int("depth", depth, 1, _MAX_DEPTH)
    n_iter = _check_int("n_iter", n_iter, 1)
    subsample = _check_int("subsample", subsample, 1)
    if not (isinstance(tol, numbers.Real) and np.isfinite(tol) and tol >= 0):
        raise ValueError(f"'tol' must be a finite number >= 0 (got {tol!r})")
    rng = _check_random_state(random_state)
    X = _as_vectors(X)
    n_all = len(X)
    X = np.ascontiguousarray(X[::subsample])
    n, d = X.shape
    if n == 0:
        raise ValueError(f"'X' must have at least 1 row after subsample={subsample} (got {n_all})")

    root = X.astype(np.float64).mean(axis=0).astype(np.float32)
    # Xc, the vectors centred on the root in float32, is exactly what the encoder computes,
    # for the decisions; X itself gives the float64 sums. Per-node count, sum and sum of
    # squares are carried from level to level and updated only by the vectors that change
    # side. The rows stay in place: each pass reads its node's plane by index.
    Xc = X - root
    X64 = X.astype(np.float64)
    S, Q = X64.sum(axis=0)[None, :], (X64 * X64).sum(axis=0)[None, :]
    del X64
    node = np.zeros(n, dtype=np.int64)
    cents = [root[None, :]]
    cnts = [np.array([n], dtype=np.int64)]
    origin = root.astype(np.float64)
    for level in range(depth):
        # The split directions' random signs, drawn here: the same stream as ever.
        signs = rng.choice(np.array([-1.0, 1.0]), size=(2**level, d))
        children, bit, cnt, S, Q = grow_level(
            X, Xc, node, cents[-1], cnts[-1], S, Q, origin, signs, n_iter, float(tol)
        )
        cents.append(children)
        cnts.append(cnt)
        node = 2 * node + bit
    return TSVQTree(tuple(cents), tuple(cnts))


def encode_greedy(tree: TSVQTree, X, level: int | None = None) -> np.ndarray:
    """Encode vectors by greedy descent: at each level, the nearer of the two children.

    Cost is ``level`` d-dimensional dot products per vector, independent of the codebook size.

    Parameters
    ----------
    tree : TSVQTree
    X : array-like, shape (n, dim)
    level : int, optional
        Level of the codes, ``0 <= level <= tree.depth``; default ``tree.depth``.

    Returns
    -------
    codes : ndarray of int64, shape (n,)
        Node indices in ``[0, 2**level)``. The code at level ``m < level`` is
        ``codes >> (level - m)`` (prefix property).
    """
    level = tree.depth if level is None else _check_level(tree, level)
    # A column slice of wider frames is read in place (the descent centres each row into a
    # scratch vector anyway). Finiteness is read from the first level's dots, which are NaN
    # or inf for every row that is (a separate isfinite pass over X cost as much as a
    # level); with no level to descend, here.
    X = _as_vectors(X, tree.dim, contiguous=False, check_finite=level == 0)
    codes = np.zeros(len(X), dtype=np.int64)
    if not level:
        return codes
    W, t = tree._heap
    # The decisions are the fit's own (tsvq_loops._dot), so the codes of the training
    # vectors are bit for bit the fit's sides.
    if descend(X, tree.centroids[0][0], W, t, level, codes) and not np.isfinite(X).all():
        raise ValueError(_NOT_FINITE)  # else a dot beyond float32 range: a valid decision
    return codes


def encode_full(tree: TSVQTree, X, level: int | None = None) -> np.ndarray:
    """Encode vectors by the nearest codeword of a level, searched exhaustively.

    The paper's encoder (the codeword "closest in Euclidean distance" among all ``2**level``).
    Scores ``x . c - ||c||**2 / 2`` come from a blocked float32 matrix product, both sides
    centred on the root centroid to keep the expansion's cancellation small. A row whose best
    and runner-up scores lie within the float32 rounding bound of each other is re-decided
    from float64 distances over its near-best candidates, so the result is the exact nearest
    codeword of the float32 vectors, not an artefact of rounding.

    Parameters
    ----------
    tree : TSVQTree
    X : array-like, shape (n, dim)
    level : int, optional
        ``0 <= level <= tree.depth``; default ``tree.depth``.

    Returns
    -------
    codes : ndarray of int64, shape (n,)
        Index of the nearest level-``level`` codeword; the lowest index among exact ties.
    """
    level = tree.depth if level is None else _check_level(tree, level)
    X = _as_vectors(X, tree.dim)
    n, d = X.shape
    root = tree.centroids[0][0]
    if level not in tree._full:
        C64 = tree.centroids[level].astype(np.float64) - root
        sq = np.einsum("ij,ij->i", C64, C64)
        # One matrix product gives x . c - ||c||**2 / 2 (to maximise): x gets a trailing 1 and
        # the codebook a trailing row of -||c||**2 / 2, which saves a pass over the scores.
        CT = np.vstack([C64.T, -0.5 * sq]).astype(np.float32)
        tree._full[level] = C64, CT, float(np.sqrt(sq.max()))
    C64, CT, c_max = tree._full[level]
    K = CT.shape[1]
    # Rounding bound of one score, whatever the BLAS summation order: the length-(d + 1) dot
    # product over |x| |c| and the norm term |c|**2 / 2, plus rounding x - root, c - root and
    # the norm term to float32: (d + 3) u |x| |c| + (d + 2) / 2 u |c|**2 (u = 2**-24).
    u = float(np.finfo(np.float32).eps) / 2
    rows = int(np.clip(_FULL_BLOCK_ELEMS // K, 256, 16384))
    codes = np.empty(n, dtype=np.int64)
    score = np.empty((min(rows, n), K), dtype=np.float32)
    xa = np.ones((min(rows, n), d + 1), dtype=np.float32)
    for s in range(0, n, rows):
        m = min(rows, n - s)
        xc = np.subtract(X[s : s + m], root, out=xa[:m, :d])
        block = np.matmul(xa[:m], CT, out=score[:m])
        code = block.argmax(axis=1)
        r = np.arange(m)
        best = block[r, code]
        block[r, code] = -np.inf
        runner_up = block.max(axis=1)
        block[r, code] = best
        x_norm = np.sqrt(np.einsum("ij,ij->i", xc, xc, dtype=np.float64))
        # Both scores can be off by the bound, so the window is twice the bound.
        window = 2 * u * ((d + 3) * x_norm * c_max + (d + 2) / 2 * c_max**2)
        close = np.flatnonzero(best - runner_up <= window)
        if len(close):
            x64 = X[s + close].astype(np.float64) - root
            cand_i, cand_j = np.nonzero(block[close] >= (best[close] - window[close])[:, None])
            diff = x64[cand_i] - C64[cand_j]
            dist = np.einsum("ij,ij->i", diff, diff)
            order = np.lexsort((cand_j, dist, cand_i))
            head = order[np.concatenate(([True], np.diff(cand_i[order]) != 0))]
            code[close] = cand_j[head]
        codes[s : s + m] = code
    return codes


def quantization_error(tree: TSVQTree, X, codes, level: int | None = None) -> float:
    """Mean squared Euclidean distance between vectors and their codewords.

    Parameters
    ----------
    tree : TSVQTree
    X : array-like, shape (n, dim)
    codes : array-like of int, shape (n,)
        Codes at ``level``, in ``[0, 2**level)``.
    level : int, optional
        Default ``tree.depth``.

    Returns
    -------
    float
        ``mean_i ||X[i] - c[codes[i]]||**2`` (summed over dimensions, in squared units of X),
        computed in float64.
    """
    level = tree.depth if level is None else _check_level(tree, level)
    X = _as_vectors(X, tree.dim)
    codes = np.asarray(codes)
    if codes.shape != (len(X),) or not np.issubdtype(codes.dtype, np.integer):
        raise ValueError(
            f"'codes' must be {len(X)} integers, one per row of X "
            f"(got shape {codes.shape}, dtype {codes.dtype})"
        )
    if len(codes) and (codes.min() < 0 or codes.max() >= 2**level):
        raise ValueError(
            f"'codes' must be in [0, {2**level}) at level {level} "
            f"(got {codes.min()}..{codes.max()})"
        )
    if not len(X):
        raise ValueError("'X' must have at least 1 row (got 0)")
    C = tree.centroids[level]
    total = 0.0
    for s in range(0, len(X), _GREEDY_ROWS):
        diff = X[s : s + _GREEDY_ROWS].astype(np.float64) - C[codes[s : s + _GREEDY_ROWS]]
        total += float(np.einsum("ij,ij->", diff, diff))
    return total / len(X)


# --- kernels ----------------------------------------------------------------------------


def _greater_side(xc: np.ndarray, node: np.ndarray, w: np.ndarray, t: np.ndarray) -> np.ndarray:
    """For each row of the centred vectors ``xc``, 1 if it lies on the ``2i+1`` side of its
    node's plane, else 0 (int64): the fit's decision, and the encoder's at every level. Ties
    go to ``2i``, so a node with two identical children sends all its vectors to ``2i``."""
    out = np.empty(len(xc), dtype=np.int64)
    plane_sides(
        np.ascontiguousarray(xc, dtype=np.float32),
        np.ascontiguousarray(w, dtype=np.float32),
        np.asarray(t, dtype=np.float32),
        np.asarray(node, dtype=np.int64),
        out,
    )
    return out


# --- validation -------------------------------------------------------------------------


_NOT_FINITE = "'X' must be finite (got NaN or inf, or a value beyond float32 range)"


def _as_vectors(
    X, dim: int | None = None, *, contiguous: bool = True, check_finite: bool = True
) -> np.ndarray:
    X = np.asarray(X)
    if X.ndim != 2:
        raise ValueError(f"'X' must be a 2-D array of shape (n, d) (got {X.ndim}-D)")
    if not (np.issubdtype(X.dtype, np.floating) or np.issubdtype(X.dtype, np.integer)):
        raise ValueError(f"'X' must hold real numbers (got dtype {X.dtype})")
    if contiguous:
        X = np.ascontiguousarray(X, dtype=np.float32)
    else:
        X = X.astype(np.float32, copy=False)
    if dim is not None and X.shape[1] != dim:
        raise ValueError(
            f"'X' must have {dim} columns, the codebook's dimension (got {X.shape[1]})"
        )
    if X.shape[1] < 1:
        raise ValueError("'X' must have at least 1 column (got 0)")
    if check_finite and not np.isfinite(X).all():
        raise ValueError(_NOT_FINITE)
    return X


def _check_int(name: str, value, low: int, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"'{name}' must be an int (got {value!r})")
    if value < low:
        raise ValueError(f"'{name}' must be >= {low} (got {value})")
    if high is not None and value > high:
        raise ValueError(f"'{name}' must be <= {high} (got {value})")
    return int(value)


def _check_level(tree: TSVQTree, level) -> int:
    return _check_int("level", level, 0, tree.depth)


def _check_random_state(random_state) -> np.random.Generator:
    if random_state is None or (
        isinstance(random_state, numbers.Integral) and not isinstance(random_state, bool)
    ):
        return np.random.default_rng(random_state)
    if isinstance(random_state, np.random.Generator):
        return random_state
    raise ValueError(
        f"'random_state' must be None, an int or a numpy.random.Generator (got {random_state!r})"
    )
