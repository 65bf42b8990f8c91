"""A stored codebook set's trees as one file a worker can load by path and sha256.

The trees live in ``codebooks`` rows, but workers never open the DuckDB file: before fanning
out, the driver writes the set's trees to ``<models folder>/trees/`` as plain arrays (an
``.npz`` read with ``allow_pickle=False``), named by the set and its content's sha256, and
hands workers (folder, file name, sha256). A refit set gets a new file; the old ones of the
same set are deleted when the new one is written.
"""

from __future__ import annotations

import functools
import hashlib
import io
import os
from pathlib import Path
from urllib.parse import quote

import numpy as np

from mocapdb import stored
from mocapdb.corpus import Corpus
from mocapdb.errors import CodebookError
from mocapdb.kernels.tsvq import TSVQTree

_FIELDS = ("level", "node", "centroid", "n_vectors")


def export_trees(corpus: Corpus, codebook_id: str, parts) -> tuple[str, str, str]:
    """(folder, file name, sha256) of a file holding the set's trees of ``parts``."""
    buf = io.BytesIO()
    arrays = {}
    for part in parts:
        rows = stored.load_tree(corpus.con, codebook_id, part).to_rows()
        arrays.update({f"{part}/{k}": rows[k] for k in _FIELDS})
    np.savez(buf, **arrays)
    data = buf.getvalue()
    sha = hashlib.sha256(data).hexdigest()
    folder = corpus.models_dir / "trees"
    folder.mkdir(parents=True, exist_ok=True)
    stem = quote(codebook_id, safe="")
    final = folder / f"{stem}.{sha[:16]}.npz"
    if not final.is_file():
        tmp = final.with_name(final.name + f".tmp-{os.getpid()}")
        tmp.write_bytes(data)
        os.replace(tmp, final)  # atomic, as every staged file
    for old in folder.glob(f"{stem}.*.npz"):
        if old != final:
            old.unlink(missing_ok=True)
    return str(folder), final.name, sha


@functools.lru_cache(maxsize=4)
def load_trees(folder: str, file_name: str, sha256: str) -> dict[str, TSVQTree]:
    """part -> tree, from a file written by :func:`export_trees`, checked by its sha256
    (loaded once per worker process)."""
    data = (Path(folder) / file_name).read_bytes()
    if hashlib.sha256(data).hexdigest() != sha256:
        raise CodebookError(f"codebook file {file_name} does not match its sha256: refusing it")
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        parts = dict.fromkeys(k.split("/", 1)[0] for k in z.files)
        return {p: TSVQTree.from_rows(*(z[f"{p}/{k}"] for k in _FIELDS)) for p in parts}
