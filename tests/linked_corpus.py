"""A small real corpus for job tests: links to a few CMU files of the shared data.

Eight labelled clips (walks, runs, jumps: the job can train on them) and a few long
unlabelled ones (over 10 s: the job segments them), with their ASF files, in the folder
layout the scanner knows (``amc/``, ``asf/``, ``labels.csv``).
"""

from __future__ import annotations

from pathlib import Path

LABELLED = ("02_01", "02_02", "07_03", "09_06", "09_11", "13_11", "13_13", "13_19")
LONG = ("14_06",)


def linked_corpus(data_dir: Path, root: Path, long=LONG) -> Path:
    """The corpus under ``root``; ``long`` names clips of the CMU extra folder to add."""
    cmu = data_dir / "cmu"
    (root / "amc").mkdir(parents=True)
    (root / "asf").mkdir()
    for clip in LABELLED:
        (root / "amc" / f"{clip}.amc").symlink_to(cmu / "amc" / f"{clip}.amc")
    for clip in long:
        (root / "amc" / f"{clip}.amc").symlink_to(cmu / "extra" / "amc" / f"{clip}.amc")
    subjects = {c.split("_")[0]: "asf" for c in LABELLED} | {
        c.split("_")[0]: "extra/asf" for c in long
    }
    for subject, folder in subjects.items():
        (root / "asf" / f"{subject}.asf").symlink_to(cmu / folder / f"{subject}.asf")
    lines = (cmu / "labels.csv").read_text().splitlines()
    keep = [lines[0]] + [row for row in lines[1:] if row.split(",")[0] in LABELLED]
    (root / "labels.csv").write_text("\n".join(keep) + "\n")
    return root


def job_command(python: str, source: Path, db: Path) -> list[str]:
    """`mocapdb run` on such a corpus, training model ``m`` on its labels."""
    return [
        python,
        "-m",
        "mocapdb",
        "run",
        str(source),
        "--db",
        str(db),
        "--model",
        "m",
        "--labels",
        str(source / "labels.csv"),
        "--label-column",
        "category",
    ]
