"""Writers of small synthetic ASF/AMC files, for tests that need tiny or broken inputs."""

from __future__ import annotations

import gzip
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# A small skeleton with the CMU naming: a DOF-less bone, 1-, 2- and 3-DOF bones, both sides.
SMALL_BONES = (
    ("lhipjoint", "root", ()),
    ("lfemur", "lhipjoint", ("rx", "ry", "rz")),
    ("ltibia", "lfemur", ("rx",)),
    ("rhipjoint", "root", ()),
    ("rfemur", "rhipjoint", ("rx", "ry", "rz")),
    ("lowerback", "root", ("rx", "ry", "rz")),
    ("thorax", "lowerback", ("rx", "ry", "rz")),
    ("rhumerus", "thorax", ("rx", "ry", "rz")),
    ("rhand", "rhumerus", ("rx", "rz")),
    ("lhumerus", "thorax", ("rx", "ry", "rz")),
)
ROOT_ORDER = ("tx", "ty", "tz", "rx", "ry", "rz")


@dataclass
class SkeletonSpec:
    bones: tuple = SMALL_BONES
    angle: str = "deg"
    root_order: tuple = ROOT_ORDER
    extra_sections: list = field(default_factory=list)

    def amc_order(self) -> list[str]:
        """Bones as an AMC frame lists them: the root, then every bone with DOFs."""
        return ["root"] + [name for name, _, dofs in self.bones if dofs]

    def n_dofs(self, bone: str) -> int:
        if bone == "root":
            return len(self.root_order)
        return len(next(d for n, _, d in self.bones if n == bone))

    def total_dofs(self) -> int:
        return sum(self.n_dofs(b) for b in self.amc_order())


def asf_text(spec: SkeletonSpec = SkeletonSpec(), *, comment: str = "synthetic") -> str:
    lines = [
        f"# {comment}",
        ":version 1.10",
        ":name TEST",
        ":units",
        "  mass 1.0",
        "  length 0.45",
        f"  angle {spec.angle}",
        ":documentation",
        "  test skeleton",
        ":root",
        "   order " + " ".join(d.upper() for d in spec.root_order),
        "   axis XYZ",
        "   position 0 0 0",
        "   orientation 0 0 0",
        ":bonedata",
    ]
    for i, (name, _, dofs) in enumerate(spec.bones, 1):
        lines += [
            "  begin",
            f"     id {i}",
            f"     name {name}",
            "     direction 0 -1 0",
            f"     length {1.5 + i}",
            "     axis 0 0 20  XYZ",
        ]
        if dofs:
            lines.append("    dof " + " ".join(dofs))
            lims = [f"({-90 - k}.0 {90 + k}.0)" for k in range(len(dofs))]
            lines.append("    limits " + lims[0])
            lines += ["           " + lim for lim in lims[1:]]
        lines.append("  end")
    lines += [":hierarchy", "  begin"]
    children: dict[str, list[str]] = {}
    for name, parent, _ in spec.bones:
        children.setdefault(parent, []).append(name)
    for parent, kids in children.items():
        lines.append(f"    {parent} {' '.join(kids)}")
    lines += ["  end"]
    lines += spec.extra_sections
    return "\n".join(lines) + "\n"


def random_frames(spec: SkeletonSpec, n_frames: int, seed: int = 0) -> np.ndarray:
    """(n_frames, total_dofs) values with 6 significant digits, as real files have."""
    rng = np.random.default_rng(seed)
    values = rng.normal(0, 60, (n_frames, spec.total_dofs()))
    return np.array([[float(f"{v:.6g}") for v in row] for row in values])


def amc_text(
    spec: SkeletonSpec,
    frames: np.ndarray,
    *,
    header=(":FULLY-SPECIFIED", ":DEGREES"),
    order: list[str] | None = None,
    newline: str = "\n",
    first_frame: int = 1,
) -> str:
    """An AMC body for ``frames`` laid out in ``spec.amc_order()``; ``order`` permutes the
    bone lines inside every frame."""
    layout = spec.amc_order()
    offsets, start = {}, 0
    for b in layout:
        offsets[b] = start
        start += spec.n_dofs(b)
    lines = ["#!OML:ASF synthetic.asf", *header]
    for i, row in enumerate(frames):
        lines.append(str(first_frame + i))
        for b in order or layout:
            vals = row[offsets[b] : offsets[b] + spec.n_dofs(b)]
            lines.append(" ".join([b] + [repr(float(v)) for v in vals]))
    return newline.join(lines) + newline


def write(path: Path, text: str | bytes, *, gz: bool = False) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    data = text.encode("latin-1") if isinstance(text, str) else text
    if gz:
        with gzip.open(path, "wb") as fh:
            fh.write(data)
    else:
        path.write_bytes(data)
    return path


def write_clip(
    folder: Path, clip_id: str, spec=SkeletonSpec(), n_frames: int = 5, seed: int = 0, **amc_kwargs
) -> tuple[Path, np.ndarray]:
    """A CMU-style pair ``folder/asf/NN.asf`` + ``folder/amc/<clip_id>.amc``."""
    subject = clip_id.split("_")[0]
    asf = folder / "asf" / f"{subject}.asf"
    if not asf.exists():
        write(asf, asf_text(spec))
    frames = random_frames(spec, n_frames, seed)
    amc = write(folder / "amc" / f"{clip_id}.amc", amc_text(spec, frames, **amc_kwargs))
    return amc, frames


def ingested_clips(folder: Path, n_frames: int, clip_ids=("05_01", "05_02", "05_03")) -> str:
    """Synthetic clips under ``folder/data`` (seeds 1, 2, ...), ingested by the CLI into
    ``folder/m.duckdb``; the database's path."""
    from click.testing import CliRunner

    from mocapdb.cli import main

    for seed, clip_id in enumerate(clip_ids, start=1):
        write_clip(folder / "data", clip_id, n_frames=n_frames, seed=seed)
    db = str(folder / "m.duckdb")
    r = CliRunner().invoke(main, ["ingest", str(folder / "data"), "--db", db])
    assert r.exit_code == 0, r.output
    return db
