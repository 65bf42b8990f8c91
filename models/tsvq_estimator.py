"""The TSVQ kernel (:mod:`mocapdb.kernels.tsvq`) as a scikit-learn transformer.

Thin on purpose: parameters are stored in ``__init__``, checked in ``fit``; the numerics live
in the kernel. ``transform`` maps each vector to its codeword index, one column of int64.
"""

from __future__ import annotations

import numbers

import numpy as np
from sklearn.base import BaseEstimator, ClassNamePrefixFeaturesOutMixin, TransformerMixin
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted, validate_data

from mocapdb.kernels.tsvq import encode_full, encode_greedy, fit_tsvq, quantization_error

_ENCODINGS = ("greedy", "full")


# Mixins before BaseEstimator: scikit-learn's check_mixin_order requires it (the MRO must let a
# mixin's __sklearn_tags__ run before BaseEstimator's).
class TSVQ(ClassNamePrefixFeaturesOutMixin, TransformerMixin, BaseEstimator):
    """Tree-structured vector quantizer: vectors in, codeword indices out.

    Parameters
    ----------
    depth : int, default 13
        Deepest tree level; level ``n`` has ``2**n`` codewords.
    n_iter : int, default 20
        Maximum Lloyd iterations per level.
    subsample : int, default 1
        Fit on every ``subsample``-th row only.
    encoding : {"greedy", "full"}, default "greedy"
        ``"greedy"``: descend the tree, nearer child at each level (cost ~ level).
        ``"full"``: the nearest of all codewords of the level, as in the paper.
    level : int or None, default None
        Level of the codes ``transform`` returns, ``0 <= level <= depth``; None means ``depth``.
    random_state : None, int or numpy.random.RandomState, default None
        Seeds the split directions; an int makes ``fit`` deterministic.
    tol : float, default 1e-4
        Relative decrease of a level's squared error below which its Lloyd iterations stop.

    Attributes
    ----------
    tree_ : mocapdb.kernels.tsvq.TSVQTree
        The fitted codebook tree (``tree_.to_rows()`` gives the ``codebooks`` table rows).
    level_ : int
        The level ``transform`` encodes at.
    n_features_in_ : int
        Vector dimension seen in ``fit``.

    Examples
    --------
    >>> import numpy as np
    >>> X = np.random.default_rng(0).normal(size=(200, 5))
    >>> TSVQ(depth=4, random_state=0).fit_transform(X).shape
    (200, 1)
    """

    def __init__(
        self,
        depth=13,
        n_iter=20,
        subsample=1,
        encoding="greedy",
        level=None,
        random_state=None,
        tol=1e-4,
    ):
        self.depth = depth
        self.n_iter = n_iter
        self.subsample = subsample
        self.encoding = encoding
        self.level = level
        self.random_state = random_state
        self.tol = tol

    def fit(self, X, y=None):
        """Grow the tree on ``X`` of shape (n_samples, n_features); ``y`` is ignored."""
        if self.encoding not in _ENCODINGS:
            raise ValueError(f"'encoding' must be one of {_ENCODINGS} (got {self.encoding!r})")
        level = self.level
        if level is not None:
            if isinstance(level, bool) or not isinstance(level, numbers.Integral):
                raise ValueError(f"'level' must be None or an int (got {level!r})")
            # Checked before the (costly) fit when depth is usable; the kernel checks depth.
            if isinstance(self.depth, numbers.Integral) and not 0 <= level <= self.depth:
                raise ValueError(f"'level' must be in [0, depth={self.depth}] (got {level})")
        X = validate_data(self, X, dtype=(np.float64, np.float32))
        # An int seed goes to the kernel as is (the estimator then fits the tree fit_tsvq fits);
        # None or a RandomState first draws one.
        rs = check_random_state(self.random_state)
        seed = (
            int(self.random_state)
            if isinstance(self.random_state, numbers.Integral)
            else int(rs.randint(np.iinfo(np.int32).max))
        )
        tree = fit_tsvq(
            X,
            self.depth,
            n_iter=self.n_iter,
            tol=self.tol,
            subsample=self.subsample,
            random_state=seed,
        )
        self.tree_ = tree
        self.level_ = tree.depth if level is None else int(level)
        return self

    def transform(self, X):
        """Codes of ``X`` (n_samples, n_features): int64 array of shape (n_samples, 1)."""
        check_is_fitted(self)
        X = validate_data(self, X, dtype=(np.float64, np.float32), reset=False)
        encode = encode_full if self.encoding == "full" else encode_greedy
        return encode(self.tree_, X, self.level_)[:, None]

    def score(self, X, y=None):
        """Negative mean squared quantization error of ``X`` at ``level_`` (higher is better)."""
        codes = self.transform(X)[:, 0]
        return -quantization_error(
            self.tree_, validate_data(self, X, reset=False), codes, self.level_
        )

    @property
    def _n_features_out(self):
        # One output column (the code), for get_feature_names_out: ["tsvq0"].
        return 1

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        # The output is integer codes, so no input float dtype is preserved.
        tags.transformer_tags.preserves_dtype = []
        return tags
