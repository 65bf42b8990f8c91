"""Estimator files beside the database, stored as data and read back under a sha256 check.

A model file is a skops archive (``<name>.<sha16>.skops``): a zip of a JSON tree and numpy
arrays, rebuilt by skops without running code of the file's choosing. Nothing is ever
unpickled, so a crafted file can do no more than fail to load:

- its bytes must hash to the sha256 the ``models`` table recorded when it was written;
- its name must lie inside the database's models folder (:func:`_inside`);
- every type it names must be in :data:`TRUSTED`: this project's estimators and the plain
  containers they hold. skops refuses any other type (``os.system``, ``builtins.eval``, a
  pickled blob) before building anything.

Models stored by older versions as pickles (``.pkl``) are refused with a message to
re-train them: a pickle can run code when loaded, and a sha256 in a table that anyone who
can write the file can also write proves nothing.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from mocapdb.errors import ModelError

FORMAT = "skops"
SUFFIX = ".skops"

# Every type a model file may name beyond what skops itself trusts (builtins, numpy arrays
# and dtypes, scikit-learn's own estimators): this project's estimators and what they hold.
# A new estimator class that is stored in a model must be added here (test_model_files
# fails otherwise).
TRUSTED = (
    "mocapdb.kernels.tsvq.TSVQTree",
    "mocapdb.models.calibration.ConfidenceCalibrator",
    "mocapdb.models.codebook_encoder.CodebookEncoder",
    "mocapdb.models.folds.FitLog",
    "mocapdb.models.fusion.SVMFusion",
    "mocapdb.models.improved.ImprovedClassifier",
    "mocapdb.models.method_a.MotionStringClassifier",
    "mocapdb.models.method_b.PoseHistogramSVM",
    "mocapdb.models.open_set.NoveltyRule",
    "mocapdb.models.open_set.ViewSumRule",
    "mocapdb.models.paper.PaperSuite",
    "mocapdb.models.ranges.RangeClassifier",
    "sklearn.svm._classes.SVC",
)


def save(obj, folder: Path, name: str) -> tuple[str, str]:
    """Write ``obj`` to ``folder/<name>.<sha16>.skops``; return (file name, sha256)."""
    import skops.io as sio

    data = sio.dumps(obj)
    untrusted = [t for t in sio.get_untrusted_types(data=data) if t not in TRUSTED]
    if untrusted:
        # Never write a file this version could not read back.
        raise ModelError(
            f"cannot store model {name!r}: it holds types mocapdb does not load "
            f"({', '.join(sorted(untrusted))}); add them to mocapdb.artifacts.TRUSTED"
        )
    sha = hashlib.sha256(data).hexdigest()
    folder.mkdir(parents=True, exist_ok=True)
    final = folder / f"{name}.{sha[:16]}{SUFFIX}"
    tmp = final.with_name(final.name + f".tmp-{os.getpid()}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, final)  # atomic: a killed save leaves no half file under the final name
    except OSError as e:
        tmp.unlink(missing_ok=True)  # e.g. ENOSPC: no half-written file left behind
        raise ModelError(f"cannot write model file {final}: {e.strerror or e}") from e
    return final.name, sha


def _inside(folder: Path, file_name: str) -> Path:
    """``folder/file_name``, refusing names that lead out of the folder."""
    path = (folder / file_name).resolve()
    if path.parent != folder.resolve():
        raise ModelError(
            f"model file {file_name!r} is not a file of the models folder {folder}: refusing it"
        )
    return path


def remove(folder: Path, file_name: str) -> None:
    """Delete an artefact that no model row names any more (a re-trained model's old one)."""
    _inside(folder, file_name).unlink(missing_ok=True)


def import_loader() -> None:
    """Import what :func:`load` needs: skops, which imports scikit-learn and lists all its
    estimators on import (~1.7 s of CPU), so a worker can do it before its first model."""
    import skops.io  # noqa: F401


def load(folder: Path, file_name: str, sha256: str, *, model: str | None = None):
    """The estimator in ``folder/file_name``, if its sha256 matches and it holds only
    :data:`TRUSTED` types; :class:`ModelError` otherwise, with nothing of the file run."""
    what = f"model {model!r}" if model else f"model file {file_name!r}"
    path = _inside(folder, file_name)
    if not file_name.endswith(SUFFIX):
        raise ModelError(
            f"{what} was stored by an older mocapdb as a pickle ({file_name}), which this "
            f"version never loads (a pickle can run code); re-train it with `mocapdb train`"
            + (f" --model {model}" if model else "")
        )
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ModelError(f"model file {path} cannot be read: {e.strerror or e}") from e
    actual = hashlib.sha256(data).hexdigest()
    if actual != sha256:
        raise ModelError(
            f"model file {path} does not match its recorded sha256 "
            f"(expected {sha256[:16]}..., got {actual[:16]}...): refusing to load it"
        )
    import skops.io as sio
    from skops.io.exceptions import UntrustedTypesFoundException

    try:
        return sio.loads(data, trusted=list(TRUSTED))
    except UntrustedTypesFoundException as e:
        raise ModelError(
            f"model file {path} names types mocapdb does not load ({e}): refusing it"
        ) from None
    except Exception as e:  # noqa: BLE001 - whatever a malformed archive raises
        raise ModelError(
            f"model file {path} is not a mocapdb model file ({type(e).__name__}: {e}): refusing it"
        ) from None
