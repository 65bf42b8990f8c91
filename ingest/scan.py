"""Finding clips: AMC files under the given paths, their skeletons, subjects and frame rates.

Naming rules of the corpora we know (CMU ``NN_TT.amc`` with ``NN.asf``; HDM05
``HDM_xx_<motion>_NNN_120.amc`` with ``HDM_xx.asf``) pair a motion with its skeleton; for
anything else the caller names the ASF. A named ASF never silently loses to the rules: a
file they pair with another skeleton is refused (see :func:`plan`). Frame rates come from
a ``--fps`` option, else from a clips CSV (columns ``clip_id`` and ``fps``) found beside the
files, else 120.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from mocapdb.errors import ParseError
from mocapdb.ingest.asf import read_asf
from mocapdb.ingest.limits import DEFAULT_LIMITS, ReadLimits, open_regular

DEFAULT_FPS = 120.0
MAX_FPS = 100_000.0  # beyond any capture system; a typo, not a rate
# Below this (a frame every 16 minutes) a rate is a typo too; 1e-300 made every duration
# 1e300 seconds (an overflow in the viewer's clock, timestamps no one can read).
MIN_FPS = 0.001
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
    return _format_of_name(path.name)


def _format_of_name(name: str) -> str | None:
    """:func:`format_of` of a bare file name (a folder listing's, without a Path each)."""
    lower = name.lower()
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
    for p in map(Path, paths):
        if p.is_dir():
            _scan_folder(p, out, errors)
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


def _scan_folder(top: Path, out: dict[Path, None], errors: list[ParseError]) -> None:
    """The motion files under ``top`` into ``out`` (resolved), in path order; symlinked
    folders are not entered (as ``Path.rglob``). Directory entries carry their type, so a
    re-run of a large corpus lists it without a stat per file, and each folder is resolved
    once, not once per file in it."""
    found: list[tuple[tuple[str, ...], os.DirEntry]] = []
    stack: list[tuple[tuple[str, ...], str]] = [((), os.fspath(top))]
    while stack:
        parts, folder = stack.pop()
        try:
            with os.scandir(folder) as it:
                entries = list(it)
        except OSError as e:  # a folder we may not list may hold clips: say so
            errors.append(ParseError(Path(folder), None, f"cannot list folder: {e.strerror or e}"))
            continue
        for entry in entries:
            rel = (*parts, entry.name)
            if _format_of_name(entry.name) is not None:
                found.append((rel, entry))
            try:
                is_dir = entry.is_dir(follow_symlinks=False)
            except OSError:
                is_dir = False
            if is_dir:
                stack.append((rel, entry.path))
    found.sort(key=lambda item: item[0])  # the order of sorted Paths: part by part
    folders: dict[str, Path] = {}
    for _, entry in found:
        try:
            is_file = entry.is_file()
        except OSError:  # a symlink loop
            is_file = False
        if not is_file:
            if entry.is_symlink():
                errors.append(_unreadable(Path(entry.path)))
            continue
        if entry.is_symlink():
            out[_resolved(Path(entry.path))] = None
            continue
        folder = os.path.dirname(entry.path)
        if folder not in folders:
            folders[folder] = _resolved(Path(folder))
        out[folders[folder] / entry.name] = None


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
    parents = {Path(d) for d in {os.path.dirname(f) for f in files}}
    folders = parents | {d.parent for d in parents}
    table: dict[str, float | ParseError] = {}
    for folder in sorted(folders):
        for csv_path in sorted(folder.glob("*.csv")):
            table.update(_fps_from_csv(csv_path))
    return table


def check_fps(value: float) -> float:
    """A frame rate, or ValueError: finite, in [MIN_FPS, MAX_FPS]."""
    if not (math.isfinite(value) and MIN_FPS <= value <= MAX_FPS):
        raise ValueError(
            f"fps must be a finite number in [{MIN_FPS:g}, {MAX_FPS:g}] (got {value!r})"
        )
    return value


def check_corpus(name: str | None) -> str | None:
    """A corpus name given by the caller (None: from the folders), or ValueError for an empty
    or blank one: almost surely a mistake (an unset shell variable), not a name to store."""
    if name is not None and not name.strip():
        raise ValueError(f"'corpus' must be a non-empty name (got {name!r})")
    return name


def _fps_from_csv(path: Path) -> dict[str, float | ParseError]:
    """clip_id -> fps of a CSV's rows; a number that is not a frame rate (NaN, 0, negative)
    is kept as the error to report for that clip, which then is not ingested."""
    try:
        # Not open(): a FIFO named *.csv beside the motion files would wait for a writer.
        raw, _ = open_regular(path, "a CSV file")
    except ParseError:
        return {}  # not a file that can be a frame-rate table
    try:
        with io.TextIOWrapper(raw, newline="", encoding="utf-8-sig", errors="replace") as fh:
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
    paired_before: Callable[[Path], tuple[str, str] | None] | None = None,
    limits: ReadLimits = DEFAULT_LIMITS,
) -> tuple[list[ClipSource], list[ParseError]]:
    """Pair every AMC under ``paths`` with its skeleton: by the naming rules, else ``asf``,
    else ``paired_before(path)`` (the (subject, ASF path) a stored clip of that file was
    paired with, or None).

    A file the naming rules pair while ``asf`` is given must find the same skeleton there
    (the same file, or one that parses the same: CRLF and comments do not count), else it
    is refused. ``asf`` does not win: it is the skeleton of the files no rule pairs, and a
    folder often holds both; winning, it would give every CMU/HDM05 subject of the run its
    bone lengths, and a later run without it (``mocapdb run`` has no ``--asf``) would pair
    the file by the rules again. ``limits`` bound the two ASF files read to compare them.

    Returns the clips to ingest and, for files that cannot be paired (no skeleton found, a
    clip id seen twice), the errors to report; those files are skipped, the rest go on.
    """
    check_corpus(corpus)
    files, errors = scan_amc_files(paths)
    rates = {} if fps is not None else read_fps_tables(files)
    sources, seen = [], {}
    given_asf = Path(asf).resolve() if asf is not None else None
    # Per folder (files come folder by folder): its corpus name, and per subject the ASF
    # found for it; a re-run of a large corpus plans thousands of files.
    corpus_in: dict[str, str] = {}
    skeleton_in: dict[tuple[str, str | None], tuple[str | None, Path | None, list[Path]]] = {}
    conflict_with: dict[Path, str | None] = {}  # a found ASF -> why it is not --asf's skeleton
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
        folder = os.path.dirname(f)
        if corpus is None and folder not in corpus_in:
            corpus_in[folder] = corpus_of(f)
        clip_corpus = corpus if corpus is not None else corpus_in[folder]
        if format_of(f) == "bvh":
            # A BVH is its own skeleton; its subject and frame rate come from the file.
            rate = fps if fps is not None else rates.get(clip_id)
            if isinstance(rate, ParseError):
                errors.append(ParseError(f, None, f"its frame rate is invalid: {rate}"))
                continue
            seen[clip_id] = f
            sources.append(ClipSource(f, clip_id, None, f, rate, clip_corpus, "bvh"))
            continue
        key = (folder, _subject_key(clip_id))
        if key not in skeleton_in:
            skeleton_in[key] = _find_skeleton(f, clip_id)
        subject, skeleton, candidates = skeleton_in[key]
        if skeleton is not None and given_asf is not None:
            if skeleton not in conflict_with:
                conflict_with[skeleton] = _named_asf_conflict(given_asf, skeleton, limits)
            if conflict_with[skeleton] is not None:
                errors.append(ParseError(f, None, conflict_with[skeleton]))
                continue
        if skeleton is None and given_asf is not None:
            skeleton, subject = given_asf, subject or Path(asf).stem
        if skeleton is None and paired_before is not None and (before := paired_before(f)):
            # A file once ingested with --asf keeps that pairing: a later run without it
            # (`mocapdb run` has no --asf) finds the file unchanged, or re-reads it so.
            subject, skeleton = before[0], Path(before[1])
        if skeleton is None:
            errors.append(ParseError(f, None, _no_skeleton(candidates)))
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
                asf=skeleton,
                fps=float(rate),
                corpus=clip_corpus,
            )
        )
    return sources, errors


def query_skeleton(amc: Path, asf=None, limits: ReadLimits = DEFAULT_LIMITS) -> Path:
    """The skeleton of one AMC file read outside the corpus (``similar FILE.amc``), paired
    as :func:`plan` pairs a file it ingests: by the naming rules, ``asf`` for a file they
    pair with nothing, and an ``asf`` that is another skeleton than the rules' refused (a
    query would otherwise be read with other bones than its clip would be ingested with).

    Raises ParseError (the AMC's path) when no skeleton is found or ``asf`` conflicts."""
    _, found, candidates = _find_skeleton(amc, clip_id_of(amc))
    given = Path(asf).resolve() if asf is not None else None
    if found is not None and given is not None:
        conflict = _named_asf_conflict(given, found, limits)
        if conflict is not None:
            raise ParseError(amc, None, conflict)
    if found is None and given is None:
        raise ParseError(amc, None, _no_skeleton(candidates))
    return found if found is not None else given


def _no_skeleton(candidates: list[Path]) -> str:
    tried = ", ".join(str(c) for c in candidates) or "no naming rule applies"
    return f"no skeleton found (tried: {tried}); pass --asf FILE"


def _named_asf_conflict(given: Path, found: Path, limits: ReadLimits) -> str | None:
    """Why the ASF named by the caller is not the skeleton ``found`` by the naming rules, or
    None when the two are the same skeleton."""
    if given == found:
        return None
    try:
        same = _content_hash(given, limits) == _content_hash(found, limits)
    except ParseError as err:
        return f"cannot compare --asf {given} with {found}, its skeleton by the naming rules: {err}"
    if same:
        return None
    return (
        f"--asf {given} is another skeleton than {found}, which the naming rules pair it "
        "with: leave out --asf (it names the skeleton of files no rule pairs) or pass that file"
    )


def _content_hash(path: Path, limits: ReadLimits) -> str:
    return read_asf(path, limits=limits).content_hash()


def _subject_key(clip_id: str) -> str | None:
    """What the naming rules take from a clip id to find its skeleton."""
    m = _CMU.match(clip_id) or _HDM.match(clip_id)
    return m.group("subject") if m else None


def _find_skeleton(amc: Path, clip_id: str) -> tuple[str | None, Path | None, list[Path]]:
    """(subject, the first candidate ASF that is a file, resolved, or None, candidates)."""
    subject, candidates = skeleton_candidates(amc, clip_id)
    found = next((c for c in candidates if c.is_file()), None)
    return subject, found.resolve() if found is not None else None, candidates
