"""`mocapdb evaluate` on label sets no protocol can use: one line in the user's terms, before
any fit; and a note where the folds run but mean less than they seem (one training subject).
Real HDM05 clips, label subsets written as CSVs a user could import."""

from __future__ import annotations

import csv
import re

import pytest
from click.testing import CliRunner
from conftest import copy_db

import mocapdb
from mocapdb.cli import main
from mocapdb.models.protocols import folds
from mocapdb.pipeline.dataset import load_dataset
from mocapdb.pipeline.evaluate import check_folds
from mocapdb.pipeline.label_sets import import_labels

SUBSETS = {
    "all": lambda r: True,
    "oneclass": lambda r: r["class"] == "depositFloorR",
    "onesubject": lambda r: r["subject"] == "bd",
    # Test subjects mm, tr and a single training subject.
    "trainedonbd": lambda r: r["subject"] in ("bd", "mm", "tr"),
    # The training subjects' clips are all of one class; the test subjects' of every class.
    "trainonekind": lambda r: r["subject"] in ("mm", "tr") or r["class"] == "squat1Reps",
}


@pytest.fixture(scope="module")
def db(real_db, data_dir, tmp_path_factory):
    folder = tmp_path_factory.mktemp("evaluate_checks")
    path = copy_db(real_db, folder)
    rows = list(csv.DictReader(open(data_dir / "hdm05" / "labels.csv")))
    with mocapdb.connect(path) as corpus:
        for name, keep in SUBSETS.items():
            f = folder / f"{name}.csv"
            with open(f, "w", newline="") as out:
                w = csv.writer(out)
                w.writerow(["clip_id", "class"])
                w.writerows([r["clip_id"], r["class"]] for r in rows if keep(r))
            import_labels(corpus, f, source=name)
    return path


@pytest.mark.parametrize(
    "source, protocol, message",
    [
        ("oneclass", "cv5", r"at least 2 classes \(labels source 'oneclass': 1: depositFloorR\)"),
        ("onesubject", "loso", r"'loso' needs labelled clips of at least 2 subjects .*: 1: bd\)"),
        ("trainonekind", "xsub", r"fold xsub: its training clips hold 1 class \(squat1Reps\)"),
    ],
)
def test_unusable_label_sets_are_one_error_line_before_any_fit(db, source, protocol, message):
    r = CliRunner().invoke(
        main,
        ["evaluate", "--db", str(db), "--labels-source", source, "--protocol", protocol],
    )
    assert r.exit_code == 1, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), r.output
    assert "fit" not in r.output  # no fold ran (progress lines say "fit ... s")
    assert re.search(message, lines[0]), lines[0]


@pytest.mark.parametrize("protocol", ["xsub", "openset"])
def test_one_training_subject_is_noted(db, protocol):
    with mocapdb.connect(db, read_only=True) as corpus:
        ds = load_dataset(corpus, ["portable+center"], source="trainedonbd")
    fold_list = folds(protocol, ds.labels, ds.subjects)
    (note,) = check_folds(ds, protocol, fold_list, "trainedonbd")
    n = len(fold_list)
    assert note.startswith("fold xsub of 1 trains" if n == 1 else f"{n} folds of {n} train")
    assert "on one subject (bd)" in note and "never meet a new actor" in note


def test_folds_of_several_training_subjects_have_no_note(db):
    with mocapdb.connect(db, read_only=True) as corpus:
        ds = load_dataset(corpus, ["portable+center"], source="trainonekind")
        full = load_dataset(corpus, ["portable+center"], source="all")
    assert check_folds(full, "xsub", folds("xsub", full.labels, full.subjects), None) == []
    assert check_folds(full, "loso", folds("loso", full.labels, full.subjects), None) == []
    # cv5 folds mix subjects by design: never noted, even with one subject's labels.
    assert check_folds(ds, "cv5", folds("cv5", ds.labels, ds.subjects), "x") == []
