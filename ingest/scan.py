"""Finding clips: AMC files under the given paths, their skeletons, subjects and frame rates.

Naming rules of the corpora we know (CMU ``NN_TT.amc`` with ``NN.asf``; HDM05
``HDM_xx_<motion>_NNN_120.amc`` with ``HDM_xx.asf``) pair a motion with its skeleton; for
anything else the caller names the ASF. Frame rates come from a ``--fps`` option, else from a
clips CSV (columns ``clip_id`` and ``fps``) found beside the files, else 120.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

from mocapdb.errors import ParseError

DEFAULT_FPS = 120.0
MAX_FPS = 100_000.0  # beyond any capture system; a typo, not a rate
AMC_SUFFIXES = (".amc", ".amc.gz")
BVH_SUFFIXES = (".bvh", ".bvh.gz")
_CMU = re.compile(r"^(?P<subject>\d+)_\d+$")
_HDM = re.compile(r"^(?P<prefix>HDM)_(?P<subject>[A-Za-z]+)_")


@dataclass(frozen=True)
class ClipSource:
    """One motion file to ingest and what it pairs with.

    ``amc`` is the motion file (an AMC or a BVH); ``asf`` its skeleton file, which for a BVH
    is the file itself. A BVH's ``subject`` is None until the file is read (its skeleton's
    key comes from the hierarchy) and its ``fps`` None unless given (it comes from the
    file's Frame Time).
    """

    amc: Path
    clip_id: str
    subject: str | None
    asf: Path
    fps: float | None
    corpus: str
    format: str = "amc"


def clip_id_of(path: Path) -> str:
    """A clip's id: an AMC's file stem; a BVH's stem and ``.bvh`` (so a BVH export of a
    take and its AMC original, as in the shared corpus, are two clips)."""
    name = path.name
    lower = name.lower()
    for suffix in BVH_SUFFIXES[::-1]:
        if lower.endswith(suffix):
            return name[: -len(suffix)] + ".bvh"
    for suffix in AMC_SUFFIXES[::-1]:  # ".amc.gz" before ".amc"
        if lower.endswith(suffix):
            return name[: -len(suffix)]
    return path.stem


def format_of(path: Path) -> str | None:
    """'amc' or 'bvh' by the file name, None for anything else."""
    lower = path.name.lower()
    if lower.endswith(AMC_SUFFIXES):
        return "amc"
    if lower.endswith(BVH_SUFFIXES):
        return "bvh"
    return None


def is_amc(path: Path) -> bool:
    """Whether ``path`` names a motion file mocapdb reads (AMC or BVH)."""
    return format_of(path) is not None


def find_amc_files(paths) -> list[Path]:
    """AMC files named directly or found under folders, sorted, each once.

    A path that does not exist raises ParseError, as does a file that is not an AMC.
    """
    return scan_amc_files(paths)[0]


def scan_amc_files(paths) -> tuple[list[Path], list[ParseError]]:
    """:func:`find_amc_files`, plus an error for every AMC-named entry under a folder that
    cannot be read as a file (a symlink loop, a dangling link): reported, never skipped
    without a word."""
    out: dict[Path, None] = {}
    errors: list[ParseError] = []
    folders: dict[Path, Path] = {}  # each folder resolved once, not once per file in it
    for p in map(Path, paths):
        if p.is_dir():
            for f in sorted(p.rglob("*")):
                if not is_amc(f):
                    continue
                if f.is_file():
                    out[_resolved_in(f, folders)] = None
                elif f.is_symlink():
                    errors.append(_unreadable(f))
        elif p.exists() or p.is_symlink():
            if not is_amc(p):
                raise ParseError(
                    p, None, "not a motion file (expected .amc, .amc.gz, .bvh or .bvh.gz)"
                )
            if not p.exists():
                raise _unreadable(p)
            out[_resolved(p)] = None
        else:
            raise ParseError(p, None, "no such file or folder")
    return list(out), errors


def _resolved_in(f: Path, folders: dict[Path, Path]) -> Path:
    """``f`` resolved, its folder's resolution cached (a re-run lists every file)."""
    if f.is_symlink():
        return _resolved(f)
    if f.parent not in folders:
        folders[f.parent] = _resolved(f.parent)
    return folders[f.parent] / f.name


def _resolved(p: Path) -> Path:
    try:
        return p.resolve(strict=True)
    except (OSError, RuntimeError):
        raise _unreadable(p) from None


def _unreadable(p: Path) -> ParseError:
    try:
        p.stat()
    except OSError as e:
        return ParseError(p, None, f"cannot read file: {e.strerror or e}")
    except RuntimeError:  # older Pythons report a loop so
        pass
    return ParseError(p, None, "cannot read file: Too many levels of symbolic links")


def _is_file(path: Path, resolved: dict[Path, Path]) -> bool:
    """Whether ``path`` is a file, remembering it resolved: a subject's files share one."""
    if path in resolved:
        return True
    if path.is_file():
        resolved[path] = path.resolve()
        return True
    return False


def skeleton_candidates(amc: Path, clip_id: str) -> tuple[str | None, list[Path]]:
    """(subject, ASF paths to try, best first) by the CMU and HDM05 naming rules."""
    m = _CMU.match(clip_id)
    if m:
        subject, name = m.group("subject"), m.group("subject") + ".asf"
    else:
        m = _HDM.match(clip_id)
        if not m:
            return None, []
        subject, name = m.group("subject"), f"HDM_{m.group('subject')}.asf"
    here = amc.parent
    return subject, [here.parent / "asf" / name, here / name, here / "asf" / name]


def corpus_of(amc: Path) -> str:
    """Default corpus name: the folder above ``amc/`` (``hdm05``, ``cmu``, ``extra``)."""
    parent = amc.parent
    return parent.parent.name if parent.name.lower() == "amc" else parent.name


def read_fps_tables(files: list[Path]) -> dict[str, float | ParseError]:
    """clip_id → fps from every CSV with those two columns beside or above the AMC folders."""
    folders = {f.parent for f in files} | {f.parent.parent for f in files}
    table: dict[str, float | ParseError] = {}
    for folder in sorted(folders):
        for csv_path in sorted(folder.glob("*.csv")):
            table.update(_fps_from_csv(csv_path))
    return table


def check_fps(value: float) -> float:
    """A frame rate, or ValueError: finite, above 0, at most MAX_FPS."""
    if not (math.isfinite(value) and 0 < value <= MAX_FPS):
        raise ValueError(f"fps must be a finite number in (0, {MAX_FPS:g}] (got {value!r})")
    return value


def _fps_from_csv(path: Path) -> dict[str, float | ParseError]:
    """clip_id -> fps of a CSV's rows; a number that is not a frame rate (NaN, 0, negative)
    is kept as the error to report for that clip, which then is not ingested."""
    try:
        with open(path, newline="", encoding="utf-8-sig", errors="replace") as fh:
            reader = csv.DictReader(fh)
            if not reader.fieldnames or not {"clip_id", "fps"} <= set(reader.fieldnames):
                return {}
            out: dict[str, float | ParseError] = {}
            for row in reader:
                try:
                    value = float(row["fps"])
                except (TypeError, ValueError):
                    continue  # not a number at all: a hint left out, the default applies
                try:
                    out[row["clip_id"]] = check_fps(value)
                except ValueError as e:
                    out[row["clip_id"]] = ParseError(path, reader.line_num, str(e))
            return out
    except OSError:
        return {}


def plan(
    paths,
    *,
    asf: Path | None = None,
    fps: float | None = None,
    corpus: str | None = None,
) -> tuple[list[ClipSource], list[ParseError]]:
    """Pair every AMC under ``paths`` with its skeleton.

    Returns the clips to ingest and, for files that cannot be paired (no skeleton found, a
    clip id seen twice), the errors to report; those files are skipped, the rest go on.
    """
    files, errors = scan_amc_files(paths)
    rates = {} if fps is not None else read_fps_tables(files)
    sources, seen, resolved = [], {}, {}
    for f in files:
        clip_id = clip_id_of(f)
        if clip_id in seen:
            errors.append(
                ParseError(
                    f,
                    None,
                    f"clip id {clip_id!r} is also the file {seen[clip_id]}; "
                    "clip ids (file stems) must be unique",
                )
            )
            continue
        if format_of(f) == "bvh":
            # A BVH is its own skeleton; its subject and frame rate come from the file.
            rate = fps if fps is not None else rates.get(clip_id)
            if isinstance(rate, ParseError):
                errors.append(ParseError(f, None, f"its frame rate is invalid: {rate}"))
                continue
            seen[clip_id] = f
            sources.append(ClipSource(f, clip_id, None, f, rate, corpus or corpus_of(f), "bvh"))
            continue
        subject, candidates = skeleton_candidates(f, clip_id)
        skeleton = next((c for c in candidates if _is_file(c, resolved)), None)
        if skeleton is None and asf is not None:
            skeleton, subject = Path(asf), subject or Path(asf).stem
        if skeleton is None:
            tried = ", ".join(str(c) for c in candidates) or "no naming rule applies"
            errors.append(
                ParseError(f, None, f"no skeleton found (tried: {tried}); pass --asf FILE")
            )
            continue
        seen[clip_id] = f
        rate = fps if fps is not None else rates.get(clip_id, DEFAULT_FPS)
        if isinstance(rate, ParseError):
            errors.append(ParseError(f, None, f"its frame rate is invalid: {rate}"))
            continue
        sources.append(
            ClipSource(
                amc=f,
                clip_id=clip_id,
                subject=subject,
                asf=resolved.get(skeleton) or skeleton.resolve(),
                fps=float(rate),
                corpus=corpus or corpus_of(f),
            )
        )
    return sources, errors
