"""The classification methods a model can be trained with, and what each one can do.

Every place that trains, labels, segments, retrieves or evaluates asks the registry, never
the method's name: adding a method is one :class:`Method` subclass and one line in
:data:`METHODS`.

A method knows how to build its estimator, which feature representations it reads, which
TSVQ codebooks it learnt (stored as codebook sets so SQL can encode with them) and how to
turn the estimator's output into a :class:`Prediction` (label, confidence, soft scores, and
the clip vectors a retrieval ranks by, where the method has them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocapdb.models.decision import UNKNOWN

__all__ = ["DEFAULT_METHOD", "METHODS", "UNKNOWN", "Method", "Prediction", "method", "user_methods"]

# The estimator classes are imported by `build` alone: they load scikit-learn, and a job
# with nothing to do (or `mocapdb --help`) should not pay for it.


@dataclass(frozen=True)
class Prediction:
    """What a model says about a batch of clips."""

    labels: np.ndarray  # (n,) the decision: a class name, or "unknown"
    confidence: np.ndarray  # (n,) in [0, 1]: probability that best_labels is right
    scores: dict[str, np.ndarray]  # score name -> (n, n_classes) soft scores
    vectors: np.ndarray | None  # (n, d) unit clip vectors, or None when the method has none
    best_labels: np.ndarray | None = None  # (n,) the best class (None: same as labels)
    novelty: np.ndarray | None = None  # (n,) open-set novelty (None: the method has none)

    @property
    def best(self) -> np.ndarray:
        """The best class of each clip, whatever the decision."""
        return self.labels if self.best_labels is None else self.best_labels


class Method:
    """One way to train a model. Subclasses set the class attributes and override what
    differs; the defaults describe the improved model's family."""

    name: str = ""
    help: str = ""
    # Trained by `mocapdb train --method NAME` (False: a companion model the job trains).
    user_facing: bool = True
    # Its models label clips (the range classifier only helps the segmenter).
    labels_clips: bool = True
    # Per-class margins on arbitrary clips (segmentation's stage 2 can use the model itself).
    has_margins: bool = False
    # Stores unit clip vectors for "clips like this one" (`similar --model`).
    has_clip_vectors: bool = False
    # Says "unknown" for clips unlike every class, with a novelty score and a threshold.
    open_set: bool = False

    def build(self, random_state: int = 0, representation: str | None = None):
        """A fresh estimator; ``representation`` (e.g. ``"portable"``, an angle encoding and
        root option) replaces the method's default feature representation."""
        raise NotImplementedError

    def representations(self, est) -> list[str]:
        reps = [est.pose_representation, est.velocity_representation]
        return [r for r in reps if r is not None]

    def encoder_names(self, est) -> list[str]:
        """The names :meth:`encoders` will give the fitted ``est``'s encoders, known before
        the fit (so training can refuse to overwrite a codebook set it does not own)."""
        streams = ["pose"] + (["velocity"] if est.velocity_representation is not None else [])
        return [f"{stream}{k}" for k in range(est.n_codebooks) for stream in streams]

    def encoders(self, est) -> dict:
        """name -> fitted CodebookEncoder (``pose0``, ``velocity0``, ... in fit order)."""
        out, seen = {}, {}
        for stream, enc in est.encoders_:
            k = seen[stream] = seen.get(stream, -1) + 1
            out[f"{stream}{k}"] = enc
        return out

    def predict(self, est, ds) -> Prediction:
        raise NotImplementedError

    def vectors(self, est, ds) -> np.ndarray:
        """(n, d) unit clip vectors of ``ds`` (methods with ``has_clip_vectors``)."""
        raise NotImplementedError(f"method {self.name!r} has no clip vectors")

    def predict_settings(self, est, ds, prediction=None) -> dict[str, np.ndarray]:
        """Closed-set labels (the best class) of every setting the estimator answers for
        (evaluation); ``prediction``, if given, is :meth:`predict` of ``ds`` already made."""
        if prediction is None:
            prediction = self.predict(est, ds)
        return {self.name: prediction.best}

    def trust(self, est) -> dict:
        """What the ``models`` row shows of the open-set rule and the calibration map:
        ``novelty_threshold`` (None: never unknown) and ``calibration`` (a JSON-ready dict,
        or None)."""
        return {"novelty_threshold": None, "calibration": None}


class Improved(Method):
    name = "improved"
    help = "this project's model: pose and velocity codeword-histogram pyramids, SVMs"
    has_margins = True
    has_clip_vectors = True
    open_set = True

    def build(self, random_state: int = 0, representation: str | None = None):
        from mocapdb.models.improved import ImprovedClassifier

        if representation is None:
            return ImprovedClassifier(random_state=random_state)
        # Poses centred per clip, velocities over 4 frames, as the default's are; one view
        # (the second one, portable, is what a portable model already is, and a per-bone
        # one would not read every rig as a portable model must).
        return ImprovedClassifier(
            pose_representation=f"{representation}+center",
            velocity_representation=f"{representation}+vel4",
            novelty_view=None,
            random_state=random_state,
        )

    def representations(self, est) -> list[str]:
        reps = super().representations(est)
        view = getattr(est, "view_representations", None)  # the range classifier has none
        # A fitted model reads the second view's features only if it has one (a corpus
        # whose rigs the portable features cannot pose is fitted with one view).
        if view is None or (hasattr(est, "svm_") and getattr(est, "view_", None) is None):
            return reps
        return reps + view()

    def predict(self, est, ds) -> Prediction:
        from mocapdb.models.open_set import unit_roots

        # Each clip judged on its most class-like trimmed range (the motion that fills most
        # of it); the clip vectors stay those of the whole clips.
        a = est.predict_open(ds)
        return Prediction(
            a.labels,
            a.confidence,
            {"improved": a.soft},
            unit_roots(a.histograms),
            a.best_labels,
            a.novelty,
        )

    def vectors(self, est, ds) -> np.ndarray:
        from mocapdb.models.open_set import unit_roots

        return unit_roots(est.transform(ds))

    def trust(self, est) -> dict:
        cal, rule = est.calibrator_, est.open_rule
        return {
            "novelty_threshold": None if rule is None else rule.describe()["threshold"],
            "calibration": {
                "confidence": None if cal is None else cal.describe(),
                "novelty": None if rule is None else rule.describe(),
            },
        }


class Ranges(Improved):
    name = "ranges"
    help = "a model's range classifier for segmentation (with crops and a mixed class)"
    user_facing = False
    labels_clips = False
    has_clip_vectors = False
    open_set = False

    def trust(self, est) -> dict:
        return Method.trust(self, est)

    def build(self, random_state: int = 0, representation: str | None = None):
        from mocapdb.models.ranges import RangeClassifier

        if representation is None:
            return RangeClassifier(random_state=random_state)
        # Uncentred: a range's histogram is a difference of prefix sums of one encoding.
        return RangeClassifier(
            pose_representation=representation,
            velocity_representation=f"{representation}+vel4",
            random_state=random_state,
        )


class Paper(Method):
    """The paper's suite; Methods A-D differ only in which of its settings answers."""

    def __init__(self, name: str, answer: str, help: str):
        self.name, self.answer, self.help = name, answer, help

    def build(self, random_state: int = 0, representation: str | None = None):
        from mocapdb.models.paper import PaperSuite

        if representation is None:
            return PaperSuite(random_state=random_state)
        return PaperSuite(representation=representation, random_state=random_state)

    def representations(self, est) -> list[str]:
        return [est.representation]

    def encoder_names(self, est) -> list[str]:
        return ["strings"]

    def encoders(self, est) -> dict:
        return {"strings": est.encoder_}

    def predict(self, est, ds) -> Prediction:
        out = est.predict_scores(ds)
        labels = out.predictions[self.answer]
        soft = out.scores[self.answer]
        col = np.searchsorted(out.classes, labels)
        confidence = soft[np.arange(len(labels)), col] / np.maximum(soft.sum(axis=1), 1e-12)
        return Prediction(labels, confidence, dict(out.scores), None)

    def predict_settings(self, est, ds, prediction=None) -> dict[str, np.ndarray]:
        # One fit of the suite answers for every setting: A-SL12 ... B-PL06, C, D.
        return dict(est.predict_scores(ds).predictions)


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Improved(),
        Ranges(),
        Paper("D", "D", "the paper's Method D (vote, SVM fusion on ties)"),
        Paper("C", "C", "the paper's Method C (vote, score fusion on ties)"),
        Paper("B", "B-PL06", "the paper's Method B (pose histograms, level 6)"),
        Paper("A", "A-SL13", "the paper's Method A (motion strings, level 13)"),
    )
}
DEFAULT_METHOD = "improved"


def method(name: str) -> Method:
    """The registered method ``name``; ValueError naming the choices otherwise."""
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(
            f"'method' must be one of {', '.join(user_methods())} (got {name!r})"
        ) from None


def user_methods() -> list[str]:
    """Names a user may train with, in the order the CLI lists them."""
    return [m.name for m in METHODS.values() if m.user_facing]
