"""Evaluation protocols as train/test index splits over a labelled clip set.

- ``cv5``: the paper's 5-fold cross-validation, each class split into 5 subsets (stratified).
  Classes with fewer clips than folds cannot appear in every fold: their clips are dealt to
  as many folds as they have clips (they are never in a training set of zero examples of
  their class by accident: see ``stratified_folds``).
- ``xsub``: cross-subject; train on every subject not in ``test_subjects`` (HDM05: train on
  bd, bk, dg, test on mm, tr).
- ``loso``: leave one subject out, one fold per subject.
- ``openset``: for each class in turn, train on the training subjects' clips of the other
  classes and test on every clip of the test subjects (HDM05: train bd, bk, dg; test mm,
  tr): the held-out class's clips are the unknowns a model should reject.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocapdb.models.folds import deal_by_class

PROTOCOLS = ("cv5", "xsub", "loso", "openset")
DEFAULT_TEST_SUBJECTS = ("mm", "tr")


@dataclass(frozen=True)
class Fold:
    name: str
    train: np.ndarray  # indices into the clip set
    test: np.ndarray
    unknown: str | None = None  # openset: the class left out of the training clips


def stratified_folds(labels, n_folds: int = 5, random_state: int = 0) -> list[Fold]:
    """Each class's clips shuffled and dealt round-robin to the folds.

    Unlike scikit-learn's StratifiedKFold this accepts classes with fewer members than
    folds (three of the six CMU paper classes have fewer than 5 clips): such a class is in
    the test set of only as many folds as it has clips, and in the training set of the
    others. The dealing starts at a different fold for each class, so small classes do not
    all pile into fold 0.
    """
    fold_of = deal_by_class(labels, n_folds, np.random.default_rng(random_state))
    return [
        Fold(f"fold{f + 1}", np.flatnonzero(fold_of != f), np.flatnonzero(fold_of == f))
        for f in range(n_folds)
    ]


def folds(
    protocol: str, labels, subjects, *, test_subjects=DEFAULT_TEST_SUBJECTS, random_state: int = 0
) -> list[Fold]:
    """The folds of ``protocol`` over clips with these labels and subjects."""
    subjects = np.asarray(subjects)
    if protocol == "cv5":
        return stratified_folds(labels, 5, random_state)
    if protocol in ("xsub", "openset"):
        test = np.isin(subjects, list(test_subjects))
        if not test.any() or test.all():
            raise ValueError(
                f"'test_subjects' {list(test_subjects)} must split the clips "
                f"(subjects present: {', '.join(sorted(set(map(str, subjects))))})"
            )
        if protocol == "xsub":
            return [Fold("xsub", np.flatnonzero(~test), np.flatnonzero(test))]
        labels = np.asarray(labels)
        classes = sorted(set(labels[~test].tolist()))
        if len(classes) < 3:
            raise ValueError(
                f"'openset' needs training clips of at least 3 classes, so that 2 remain "
                f"when one is held out (got {len(classes)})"
            )
        return [
            Fold(
                f"openset-{c}",
                np.flatnonzero(~test & (labels != c)),
                np.flatnonzero(test),
                unknown=c,
            )
            for c in classes
        ]
    if protocol == "loso":
        return [
            Fold(f"loso-{s}", np.flatnonzero(subjects != s), np.flatnonzero(subjects == s))
            for s in sorted(set(subjects))
        ]
    raise ValueError(f"'protocol' must be one of {', '.join(PROTOCOLS)} (got {protocol!r})")
