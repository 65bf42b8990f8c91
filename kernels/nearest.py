"""Top-k neighbour lists of a corpus of motion strings, kept up to date as clips come and go.

The list of clip ``i`` holds the ``k`` other clips with the largest SRP of ``i`` (as ``S1``)
against them, ties broken by clip id (the order of ``ids``).  :func:`update_lists` takes the
lists stored so far and returns only the lists that change, from the rows and columns of the
similarity matrix that involve clips without a list (:func:`similarity_lines`), never the
pairs of two clips that both have one:

* a clip without a list (new, or whose string was replaced: the caller deletes the rows of a
  changed string and every row naming it, so a list only ever holds unchanged strings) gets
  its list from its row against all;
* a stored list holding ``k`` clips, or every other clip, is the top of what it was computed
  over minus what left since (a top-``c`` list with some members removed is the top of the
  rest), so the new top ``k`` is among it and the clips without a list: it is merged with
  their column, and rewritten only when one of them enters it or it lost a member;
* a shorter list (a member was replaced, and the next best is unknown) is computed again
  from its row.

The result equals lists computed from the whole matrix, with the same ties (see
``tests/test_nearest.py``).  Pure numpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .similarity import similarity_lines

__all__ = ["Lists", "update_lists"]


@dataclass(frozen=True)
class Lists:
    """Neighbour lists as flat rows, each list best first.

    Attributes
    ----------
    clip_id, neighbor_id : ndarray of str, shape (r,)
    rank : ndarray of int64, shape (r,)
        1-based position in the list.
    srp, mlm : ndarray of float64, shape (r,)
    """

    clip_id: np.ndarray
    neighbor_id: np.ndarray
    rank: np.ndarray
    srp: np.ndarray
    mlm: np.ndarray

    @classmethod
    def empty(cls) -> Lists:
        none = np.zeros(0, dtype=np.int64)
        return cls(np.zeros(0, dtype=str), np.zeros(0, dtype=str), none, none * 1.0, none * 1.0)

    def __len__(self) -> int:
        return int(self.rank.size)


@dataclass(frozen=True)
class Update:
    """What :func:`update_lists` found to change.

    Attributes
    ----------
    lists : Lists
        The complete new lists of the clips in ``rewritten``.
    cleared : ndarray of str
        Every clip whose stored rows must go: ``rewritten`` plus the stored lists of clips
        that have no string any more.
    fresh : int
        Lists computed from a whole row (clips without a list, and short lists).
    merged : int
        Stored lists merged with the new clips (rewritten or not).
    """

    lists: Lists
    cleared: np.ndarray
    fresh: int
    merged: int

    @property
    def rewritten(self) -> int:
        return int(np.unique(self.lists.clip_id).size)


def _top(owner, neighbor, srp, mlm, k: int):
    """The first ``k`` rows of each owner by (srp descending, neighbor ascending)."""
    order = np.lexsort((neighbor, -srp, owner))
    owner, neighbor, srp, mlm = owner[order], neighbor[order], srp[order], mlm[order]
    first = np.ones(owner.size, dtype=bool)
    first[1:] = owner[1:] != owner[:-1]
    start = np.maximum.accumulate(np.where(first, np.arange(owner.size), 0))
    rank = np.arange(owner.size) - start + 1
    keep = rank <= k
    return owner[keep], neighbor[keep], rank[keep], srp[keep], mlm[keep]


def _stored(ids: np.ndarray, old: Lists):
    """Stored rows as indices into ``ids``; rows naming a clip that is gone are dropped."""
    m = ids.size

    def find(names):
        pos = np.minimum(np.searchsorted(ids, names), max(m - 1, 0))
        return pos, (ids[pos] == names) if m else np.zeros(names.size, dtype=bool)

    clip_id = np.asarray(old.clip_id, dtype=str)
    own, own_ok = find(clip_id)
    nb, nb_ok = find(np.asarray(old.neighbor_id, dtype=str))
    gone = np.unique(clip_id[~own_ok])
    # A list that lost a member changes even when nothing new enters it.
    lost = np.zeros(m, dtype=bool)
    lost[own[own_ok & ~nb_ok]] = True
    ok = own_ok & nb_ok & (own != nb)
    srp, mlm = np.asarray(old.srp, dtype=float), np.asarray(old.mlm, dtype=float)
    return own[ok], nb[ok], srp[ok], mlm[ok], gone, lost


def update_lists(
    ids: Sequence[str] | np.ndarray,
    strings: Sequence,
    old: Lists,
    *,
    k: int = 10,
    chunk: int = 256,
) -> Update:
    """The neighbour lists that change when the corpus is ``ids`` / ``strings``.

    Parameters
    ----------
    ids : sequence of str, shape (m,)
        Clip ids, strictly increasing (their order breaks ties).
    strings : sequence of array_like of int, length m
        Each clip's motion string.
    old : Lists
        The stored lists.  Rows of a clip whose string changed, and rows naming it, must be
        gone already (they are the caller's to delete with the string); rows naming clips
        not in ``ids`` are dropped here.  ``Lists.empty()`` computes every list.
    k : int, default 10
        List length (``min(k, m - 1)`` when the corpus is smaller).
    chunk : int, default 256
        Clips compared with all at once (memory about ``64 * chunk * m`` bytes).

    Returns
    -------
    Update
    """
    names = np.asarray(ids, dtype=str)
    m = names.size
    if m != len(strings):
        raise ValueError(
            f"'ids' and 'strings' must have one entry per clip (got {m} and {len(strings)})"
        )
    if m > 1 and not (names[1:] > names[:-1]).all():
        raise ValueError("'ids' must be strictly increasing")
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise ValueError(f"'k' must be an integer >= 1 (got {k!r})")
    own, nb, srp, mlm, gone, lost = _stored(names, old)
    count = np.bincount(own, minlength=m)
    without = count == 0
    # Merging is exact when the list holds k clips, or with the clips without a list every
    # clip (module docstring); otherwise the list is computed again.
    covered = np.bincount(own[~without[nb]], minlength=m) + int(without.sum())
    enough = (count >= k) | (covered >= m - 1)
    fresh = (without | ~enough) & (m > 1)  # a clip alone has an empty list, complete
    lines = np.flatnonzero(fresh)
    merge = ~fresh
    keep = merge[own] & ~fresh[nb]
    # The k-th stored entry of each merged list: a new clip enters only if it beats it.
    o, n, _, s, _ = _top(own[keep], nb[keep], srp[keep], mlm[keep], k)
    ends = np.flatnonzero(np.r_[o[1:] != o[:-1], True]) if o.size else np.zeros(0, np.intp)
    at_k = ends[np.bincount(o, minlength=m)[o[ends]] >= k]  # lists still holding k entries
    kth_srp = np.full(m, -np.inf)  # a shorter list takes every candidate
    kth_nb = np.full(m, m)
    kth_srp[o[at_k]], kth_nb[o[at_k]] = s[at_k], n[at_k]
    parts = [(own[keep], nb[keep], srp[keep], mlm[keep])]
    fresh_rows = []
    rows_of = np.flatnonzero(merge)
    for part, rows, cols in similarity_lines(strings, lines, against=rows_of, chunk=chunk):
        # Fresh lists: the whole row without the clip itself; only entries at least as
        # large as the row's k-th largest can make the list, so only those are sorted.
        score = rows.srp.copy()
        score[np.arange(part.size), part] = -np.inf
        kk = min(k, m - 1)
        if kk:
            kth = -np.partition(-score, kk - 1, axis=1)[:, kk - 1 : kk]
            r, c = np.nonzero(score >= kth)
            fresh_rows.append(_top(part[r], c, score[r, c], rows.mlm[r, c], k))
        # Merged lists: the column entries that beat the list's k-th.
        cs, cm = cols.srp, cols.mlm
        ks, kn = kth_srp[rows_of, None], kth_nb[rows_of, None]
        beats = (cs > ks) | ((cs == ks) & (part[None, :] < kn))
        i, j = np.nonzero(beats)
        parts.append((rows_of[i], part[j], cs[i, j], cm[i, j]))
    o, n, s, ml = (np.concatenate(x) for x in zip(*parts, strict=True))
    o, n, rank, s, ml = _top(o, n, s, ml, k)
    # A merged list changes when a clip entered it, it lost a member, or k fell.
    mine = merge[own]
    entered = np.zeros(m, dtype=bool)
    entered[o[_entered(o, n, own[mine], nb[mine], m)]] = True
    changed = merge & (entered | lost | (np.bincount(o, minlength=m) != count))
    sel = changed[o]
    out = [(o[sel], n[sel], rank[sel], s[sel], ml[sel])] + fresh_rows
    o, n, rank, s, ml = (np.concatenate(x) for x in zip(*out, strict=True))
    lists = Lists(names[o], names[n], rank.astype(np.int64), s.astype(float), ml.astype(float))
    cleared = np.concatenate([names[changed | fresh], gone])
    return Update(lists, cleared, fresh=int(lines.size), merged=int(merge.sum()))


def _entered(owner, neighbor, old_owner, old_neighbor, m: int) -> np.ndarray:
    """Whether each (owner, neighbor) pair is absent from the stored pairs."""
    key = owner.astype(np.int64) * m + neighbor
    old_key = np.sort(old_owner.astype(np.int64) * m + old_neighbor)
    pos = np.minimum(np.searchsorted(old_key, key), max(old_key.size - 1, 0))
    return (old_key[pos] != key) if old_key.size else np.ones(key.size, dtype=bool)
