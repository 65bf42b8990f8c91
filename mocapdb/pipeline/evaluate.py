"""``mocapdb evaluate``: every method and setting on the folds of a protocol.

Each fold fits the paper's suite (Methods A-D, every level) and the improved model on the
fold's training clips only, then predicts its test clips; the fit logs of both are checked
against the test ids before any prediction is counted, so a leak fails loudly instead of
inflating a figure.

Closed-set protocols (cv5, xsub, loso) count the best class of each clip, and measure how
well the default model's confidence is calibrated: the expected calibration error (ECE) in
``report.json`` and a reliability diagram. ``openset`` trains the default model without one
class at a time and reports, per held-out class and overall, the AUROC of its novelty score
for known against unknown clips, and at its stored threshold the known clips labelled right
and the unknown clips rejected.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mocapdb.corpus import Corpus
from mocapdb.errors import MocapdbError
from mocapdb.models.protocols import DEFAULT_TEST_SUBJECTS, folds
from mocapdb.models.registry import DEFAULT_METHOD, UNKNOWN, Prediction
from mocapdb.models.registry import method as method_of
from mocapdb.pipeline.dataset import load_dataset
from mocapdb.plots import confusion_png, reliability_png

# Rows printed first, in this order; every other setting follows.
HEADLINE = ("default", "D", "C", "A-SL12", "A-SL13", "A-ML12", "A-ML13", "B-PL04", "B-PL06")


@dataclass
class _Tally:
    """Pooled predictions of one method over the folds of one seed."""

    truth: list = field(default_factory=list)
    pred: list = field(default_factory=list)
    confidence: list = field(default_factory=list)

    def add(self, truth, pred, confidence=None):
        self.truth += list(truth)
        self.pred += list(pred)
        if confidence is not None:
            self.confidence += [float(c) for c in confidence]

    def ece(self) -> float | None:
        if not self.confidence:
            return None
        from mocapdb.models.calibration import expected_calibration_error

        right = np.array(self.truth) == np.array(self.pred)
        return expected_calibration_error(np.array(self.confidence), right)

    def accuracy(self) -> float:
        return float(np.mean(np.array(self.truth) == np.array(self.pred)))


@dataclass
class FoldFit:
    """One estimator fitted on a fold's training clips and its predictions on the test clips
    (the paper suite predicts every setting: A-SL12, B-PL04, C, D, ...)."""

    estimator: object
    predictions: dict
    fit_s: float
    predict_s: float
    answer: Prediction | None = None  # the method's own answer (labels, confidence, novelty)


def fit_predict_fold(
    method: str, train, test, seed: int, protocol: str, *, answer: bool = False
) -> FoldFit:
    """Fit ``method`` on ``train``, check that no test clip reached any fit, predict ``test``
    (every setting's best class; with ``answer``, also the method's full answer, from the
    same prediction where the method has a single setting)."""
    kind = method_of(method)
    est = kind.build(seed)
    t0 = time.perf_counter()
    # Inner CV by subject where the protocol holds subjects out, like the outer one.
    groups = train.subjects if protocol in ("xsub", "loso", "openset") else None
    est.fit(train, train.labels, groups=groups)
    t1 = time.perf_counter()
    check_no_leak(est, test.clip_ids)
    if answer:
        p = kind.predict(est, test)
        preds = kind.predict_settings(est, test, p)
    else:
        p, preds = None, kind.predict_settings(est, test)
    return FoldFit(est, preds, t1 - t0, time.perf_counter() - t1, p)


def check_no_leak(est, test_ids) -> None:
    seen = {str(c) for _, ids in est.fit_log_ for c in ids}
    leaked = seen & {str(c) for c in test_ids}
    if leaked:
        raise MocapdbError(f"test clips reached a fit: {sorted(leaked)[:5]}")


@dataclass
class _Runs:
    """What the folds produced: pooled predictions per setting and seed, times, fold rows."""

    tallies: dict[str, list[_Tally]] = field(default_factory=dict)
    timing: dict[str, list[float]] = field(default_factory=dict)
    fold_rows: list[dict] = field(default_factory=list)
    open_rows: list[dict] = field(default_factory=list)  # openset: one per (seed, class)


def evaluate(
    corpus: Corpus,
    protocol: str,
    *,
    source: str | None = None,
    test_subjects=DEFAULT_TEST_SUBJECTS,
    seeds=(0,),
    out: str | Path | None = None,
    progress=None,
    paper: bool = True,
) -> dict:
    """Run the protocol; return the report (and write it under ``out``)."""
    if out is not None:
        out = corpus.check_output(out)  # before minutes of folds, not after
    kinds = {"default": DEFAULT_METHOD}
    if paper and protocol != "openset":  # the paper's methods have no open-set rule
        kinds["paper"] = "D"
    reps = sorted(
        {r for m in kinds.values() for r in method_of(m).representations(method_of(m).build())}
    )
    ds = load_dataset(corpus, reps, source=source)
    runs = _Runs()
    notes: list[str] = []
    for seed in seeds:
        fold_list = folds(
            protocol, ds.labels, ds.subjects, test_subjects=test_subjects, random_state=seed
        )
        if seed == seeds[0]:  # the folds' shapes do not depend on the seed
            notes = check_folds(ds, protocol, fold_list, source)
        per_seed: dict[str, _Tally] = {}
        for fold in fold_list:
            _run_fold(ds, fold, kinds, seed, protocol, per_seed, runs, progress)
        for name, tally in per_seed.items():
            runs.tallies.setdefault(name, []).append(tally)
    if protocol == "openset":
        report = _open_report(ds, source, test_subjects, seeds, runs)
    else:
        report = _report(ds, protocol, source, test_subjects, seeds, runs)
    report["notes"] = notes
    if out is not None:
        _write(report, runs, Path(out))
    return report


def check_folds(ds, protocol: str, fold_list, source: str | None) -> list[str]:
    """Refuse, before any fit, folds no model can be trained or judged on, in the user's
    terms (a model would say "'y' must hold at least 2 classes"); return notes on folds that
    run but whose figures mean less than they seem to."""
    named = f"labels source {source!r}" if source else "the labels"
    classes = sorted(set(ds.labels.tolist()))
    if len(classes) < 2:
        raise MocapdbError(
            f"evaluate needs labelled clips of at least 2 classes ({named}: "
            f"{len(classes)}{': ' + ', '.join(classes) if classes else ''})"
        )
    subjects = sorted(set(map(str, ds.subjects)))
    if protocol == "loso" and len(subjects) < 2:
        raise MocapdbError(
            f"'loso' needs labelled clips of at least 2 subjects ({named}: "
            f"{len(subjects)}: {', '.join(subjects)})"
        )
    alone: dict[str, list[str]] = {}  # the one training subject -> its folds
    for fold in fold_list:
        train_classes = sorted(set(ds.labels[fold.train].tolist()))
        if len(train_classes) < 2:
            raise MocapdbError(
                f"fold {fold.name}: its training clips hold {len(train_classes)} class "
                f"({', '.join(train_classes) or 'no clip'}); a model needs 2 ({named})"
            )
        train_subjects = sorted(set(map(str, ds.subjects[fold.train])))
        if protocol != "cv5" and len(train_subjects) == 1:
            alone.setdefault(train_subjects[0], []).append(fold.name)
    return [
        f"{_count(names, 'fold')} of {len(fold_list)} train{'s' if len(names) == 1 else ''} "
        f"on one subject ({subject}): the inner cross-validation then holds out clips of "
        f"that subject, not subjects, so confidence and the rejection threshold never meet "
        f"a new actor (expect other actors' clips to look unfamiliar: low confidence, "
        f"rejected as unknown)"
        for subject, names in alone.items()
    ]


def _count(names: list[str], noun: str) -> str:
    return f"{noun} {names[0]}" if len(names) == 1 else f"{len(names)} {noun}s"


def _run_fold(ds, fold, kinds, seed, protocol, per_seed, runs: _Runs, progress) -> None:
    train, test = ds.subset(fold.train), ds.subset(fold.test)
    for kind, method in kinds.items():
        fitted = fit_predict_fold(method, train, test, seed, protocol, answer=kind == "default")
        if kind == "paper":
            for name, p in fitted.predictions.items():
                per_seed.setdefault(name, _Tally()).add(test.labels, p)
        else:
            a = fitted.answer
            known = (
                np.ones(len(test), bool) if fold.unknown is None else test.labels != fold.unknown
            )
            per_seed.setdefault("default", _Tally()).add(
                test.labels[known], a.best[known], a.confidence[known]
            )
            if fold.unknown is not None:
                runs.open_rows.append(_open_row(seed, fold, test.labels, a, fitted.estimator))
        runs.timing.setdefault(kind + ":fit", []).append(fitted.fit_s)
        runs.timing.setdefault(kind + ":predict", []).append(fitted.predict_s)
        runs.fold_rows.append(
            {
                "seed": seed,
                "fold": fold.name,
                "kind": kind,
                "n_train": len(train),
                "n_test": len(test),
                "fit_s": fitted.fit_s,
                "predict_s": fitted.predict_s,
            }
        )
        if progress:
            progress(
                f"seed {seed} {fold.name} {kind}: {len(train)} train / "
                f"{len(test)} test clips, fit {fitted.fit_s:.1f} s"
            )


def _open_row(seed, fold, truth, a: Prediction, est) -> dict:
    """One held-out class of the openset protocol: what the model trained without it did."""
    from mocapdb.models.open_set import auroc

    unknown = truth == fold.unknown
    novelty = np.nan_to_num(np.asarray(a.novelty, float), nan=-np.inf)
    rule = getattr(est, "open_rule", None)
    return {
        "seed": seed,
        "held_out": fold.unknown,
        "n_known": int((~unknown).sum()),
        "n_unknown": int(unknown.sum()),
        "auroc": auroc(novelty, unknown),
        "known_accuracy": float(np.mean(a.labels[~unknown] == truth[~unknown])),
        "known_closed_accuracy": float(np.mean(a.best[~unknown] == truth[~unknown])),
        "known_rejected": float(np.mean(a.labels[~unknown] == UNKNOWN)),
        "unknown_rejected": float(np.mean(a.labels[unknown] == UNKNOWN)),
        "threshold": None if rule is None else rule.describe()["threshold"],
        "simulated": None if rule is None else rule.sim_,
        # Kept for the pooled figures; dropped from report.json.
        "_novelty": novelty.tolist(),
        "_unknown": unknown.tolist(),
        "_known_right": (a.labels[~unknown] == truth[~unknown]).tolist(),
        "_unknown_rejected": (a.labels[unknown] == UNKNOWN).tolist(),
    }


def _open_report(ds, source, test_subjects, seeds, runs: _Runs) -> dict:
    from mocapdb.models.open_set import auroc

    rows = runs.open_rows
    per_class = []
    for c in sorted({r["held_out"] for r in rows}):
        mine = [r for r in rows if r["held_out"] == c]
        entry = {"held_out": c, "n_known": mine[0]["n_known"], "n_unknown": mine[0]["n_unknown"]}
        for key in ("auroc", "known_accuracy", "known_closed_accuracy", "unknown_rejected"):
            entry[key] = float(np.mean([r[key] for r in mine]))
        entry["threshold"] = [r["threshold"] for r in mine]
        entry["simulated"] = [r["simulated"] for r in mine]
        per_class.append(entry)
    by_seed = {s: [r for r in rows if r["seed"] == s] for s in seeds}

    def pooled(key):
        return float(np.mean([np.mean(sum((r[key] for r in rs), [])) for rs in by_seed.values()]))

    pooled_auroc = float(
        np.mean(
            [
                auroc(sum((r["_novelty"] for r in rs), []), sum((r["_unknown"] for r in rs), []))
                for rs in by_seed.values()
            ]
        )
    )
    timing = runs.timing
    result = {
        "method": "default",
        "auroc": float(np.mean([e["auroc"] for e in per_class])),
        "auroc_min": float(np.min([e["auroc"] for e in per_class])),
        "auroc_pooled": pooled_auroc,
        "known_accuracy": pooled("_known_right"),
        "unknown_rejected": pooled("_unknown_rejected"),
        "closed_ece": runs.tallies["default"][0].ece(),
        "per_class": per_class,
        "fit_seconds": float(np.sum(timing["default:fit"]) / len(seeds)),
        "predict_seconds": float(np.sum(timing["default:predict"]) / len(seeds)),
    }
    return {
        "protocol": "openset",
        "labels_source": source,
        "n_clips": len(ds),
        "test_subjects": list(test_subjects),
        "seeds": list(seeds),
        "classes": sorted(set(ds.labels)),
        "results": [result],
        "folds": runs.fold_rows,
    }


def _report(ds, protocol, source, test_subjects, seeds, runs: _Runs) -> dict:
    tallies, timing = runs.tallies, runs.timing
    names = [n for n in HEADLINE if n in tallies] + sorted(n for n in tallies if n not in HEADLINE)
    results = []
    for name in names:
        accs = [t.accuracy() for t in tallies[name]]
        kind = "default" if name == "default" else "paper"
        results.append(
            {
                "method": name,
                "accuracy": float(np.mean(accs)),
                "std": float(np.std(accs)),
                "per_seed": accs,
                "n_test": len(tallies[name][0].truth),
                "fit_seconds": float(np.sum(timing[kind + ":fit"]) / len(seeds)),
                "predict_seconds": float(np.sum(timing[kind + ":predict"]) / len(seeds)),
            }
        )
        if name == "default":
            # Expected calibration error of the confidence, per seed (0 = calibrated).
            eces = [t.ece() for t in tallies[name]]
            results[-1]["ece"] = float(np.mean(eces))
            results[-1]["ece_per_seed"] = eces
    classes = sorted(set(ds.labels))
    per_class = {}
    for name in [n for n in ("default", "D", "C", "A-SL12", "B-PL04") if n in tallies]:
        t = tallies[name][0]
        truth, pred = np.array(t.truth), np.array(t.pred)
        per_class[name] = {c: float(np.mean(pred[truth == c] == c)) for c in classes}
    return {
        "protocol": protocol,
        "labels_source": source,
        "n_clips": len(ds),
        "test_subjects": list(test_subjects) if protocol == "xsub" else None,
        "seeds": list(seeds),
        "classes": classes,
        "results": results,
        "per_class": per_class,
        "folds": runs.fold_rows,
    }


def _write(report: dict, runs: _Runs, out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.json").write_text(json.dumps(_public(report), indent=2))
    except OSError as e:
        raise MocapdbError(f"cannot write the report under {out}: {e.strerror or e}") from e
    t = runs.tallies["default"][0]
    title = f"{report['protocol']}: default model"
    if report["protocol"] == "openset":
        title += " (known clips, best class)"
    truth = np.array(t.truth)
    confusion_png(truth, np.array(t.pred), report["classes"], out / "confusion.png", title)
    reliability_png(
        np.array(t.confidence), truth == np.array(t.pred), out / "reliability.png", title
    )


def _public(report):
    """The report without the per-clip lists kept for pooling (keys starting with _)."""
    if isinstance(report, dict):
        return {k: _public(v) for k, v in report.items() if not str(k).startswith("_")}
    if isinstance(report, list):
        return [_public(v) for v in report]
    return report


def format_report(report: dict) -> str:
    """Table III style: every method and setting; then per-class accuracy (Tables IV-VI).
    For ``openset``: AUROC, known accuracy and unknown rejection per held-out class."""
    notes = [f"note: {n}" for n in report.get("notes", [])]
    if report["protocol"] == "openset":
        return "\n".join([_format_open(report), *notes])
    lines = [
        f"protocol {report['protocol']}: {report['n_clips']} clips, seeds {report['seeds']}",
        f"{'method':10s} {'accuracy':>9s} {'± std':>7s} {'n_test':>7s} {'ECE':>7s}",
    ]
    for r in report["results"]:
        ece = f"{r['ece']:7.3f}" if r.get("ece") is not None else ""
        lines.append(
            f"{r['method']:10s} {r['accuracy']:9.1%} {r['std']:7.1%} {r['n_test']:7d} {ece}"
        )
    if report["per_class"]:
        names = list(report["per_class"])
        lines += ["", "per class: " + "  ".join(f"{n:>8s}" for n in names)]
        for c in report["classes"]:
            lines.append(
                f"{c[:28]:28s}" + "  ".join(f"{report['per_class'][n][c]:8.1%}" for n in names)
            )
    return "\n".join(lines + notes)


def _format_open(report: dict) -> str:
    (r,) = report["results"]
    lines = [
        f"protocol openset: {report['n_clips']} clips, seeds {report['seeds']}; each class "
        f"held out of training in turn, test subjects {', '.join(report['test_subjects'])}",
        f"{'held-out class':28s} {'AUROC':>6s} {'known acc':>9s} {'rejected':>8s}",
    ]
    for e in r["per_class"]:
        lines.append(
            f"{e['held_out'][:28]:28s} {e['auroc']:6.3f} {e['known_accuracy']:9.1%} "
            f"{e['unknown_rejected']:8.1%}"
        )
    lines.append(
        f"{'overall (mean; pooled AUROC ' + format(r['auroc_pooled'], '.3f') + ')':28s} "
        f"{r['auroc']:6.3f} {r['known_accuracy']:9.1%} {r['unknown_rejected']:8.1%}"
    )
    return "\n".join(lines)
