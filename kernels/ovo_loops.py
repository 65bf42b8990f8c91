"""The one-against-one tally of a multi-class SVM's decision values, compiled (numba).

:func:`mocapdb.models.svm.ovo_votes` and :func:`mocapdb.models.svm.class_margins` read, for
each of n rows, the ``k (k - 1) / 2`` pairwise decision values. In numpy that is a Python
loop over the pairs with four whole-column operations each: 220 calls for HDM05's 11
classes, whatever n, and a model's inner search tallies some 300 held-out folds of 20-40
clips. Here it is one call. Every sum is taken in the numpy loop's order (pair by pair), so
the values are the same bit for bit (``tests/test_svm.py`` compares).
"""

from __future__ import annotations

import numba

__all__ = ["tally"]


@numba.njit(nogil=True, cache=True, boundscheck=False)
def tally(dec, votes, conf, weakest, nan_votes_for_j):
    """Votes, summed signed decision values and (if ``weakest`` has rows) the weakest
    pairwise win of each class, from ``dec`` (n, k (k - 1) / 2) in libsvm's pair order
    ((0, 1), (0, 2), ..., (1, 2), ...; positive: a vote for the first class).

    ``votes``, ``conf`` (n, k) start at zero; ``weakest`` (n, k) at +inf, or has no rows.
    ``nan_votes_for_j``: a NaN decision is a vote for the second class (``not d > 0``, as
    :func:`mocapdb.models.svm.ovo_votes` counts) rather than for neither (``d <= 0``)."""
    n, k = votes.shape
    margins = weakest.shape[0] > 0
    for r in range(n):
        p = 0
        for i in range(k):
            for j in range(i + 1, k):
                d = dec[r, p]
                if d > 0:
                    votes[r, i] += 1.0
                elif nan_votes_for_j or d <= 0:
                    votes[r, j] += 1.0
                conf[r, i] += d
                conf[r, j] -= d
                if margins:
                    weakest[r, i] = min(weakest[r, i], d)
                    weakest[r, j] = min(weakest[r, j], -d)
                p += 1
