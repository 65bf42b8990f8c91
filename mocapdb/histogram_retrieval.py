"""Query by example with a stored model's representation: its histogram pyramids.

The improved model describes a clip by pose and velocity codeword-histogram pyramids
(:meth:`mocapdb.models.improved.ImprovedClassifier.transform`). Ranking the corpus by the
Hellinger affinity of those vectors (the cosine of their square roots) retrieves same-class
clips better than motion strings, DTW or MiniRocket features on HDM05 (``bench/retrieve.py``).
Its codebooks were fitted on the model's training clips; the ranking itself uses no label.

The vectors are stored by labelling (``clip_vectors``: square-rooted, unit length), so a
query reads them and computes one dot product per clip; plain SQL can rank by
``list_dot_product`` over the same table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocapdb import sqlfiles
from mocapdb.dataset import frames_dataset
from mocapdb.errors import MocapdbError
from mocapdb.retrieval import is_file_query, read_query_file, top_k


@dataclass(frozen=True)
class ModelHit:
    clip_id: str
    rank: int
    affinity: float  # Hellinger affinity in [0, 1]; 1 = identical histograms


def similar_by_model(con, db_path, model: str, query, *, k: int = 10, asf=None):
    """The ``k`` corpus clips whose histograms under ``model`` are closest to ``query``'s
    (a clip id, or an AMC file outside the corpus); a clip is never its own neighbour."""
    from mocapdb.train import load_model, model_row, unit_roots

    row = model_row(con, model)  # the estimator is unpickled only to encode a file query
    if row["method"] != "improved":
        raise MocapdbError(
            f"model {model!r} ({row['method']}) has no histogram representation to rank by; "
            "use an improved model, or rank by motion strings (without --model)"
        )
    reps = row["representations"]
    rows = sqlfiles.run(con, "retrieval.sql", "clip_vectors_of", {"model": model})
    if not rows:
        raise MocapdbError(f"no clip vectors of model {model!r}: run `mocapdb label` first")
    ids = [r[0] for r in rows]
    corpus = np.array([r[1] for r in rows], dtype=np.float32)
    if query in ids:
        q, skip = corpus[ids.index(query)], query
    elif is_file_query(query):
        values, layout = read_query_file(query, asf)
        one = frames_dataset([values], layout, reps, ["query"])
        _, est = load_model(con, db_path, model)
        q, skip = unit_roots(est.transform(one))[0].astype(np.float32), None
    else:
        raise MocapdbError(f"{query!r} is neither a clip of the corpus nor an AMC file")
    affinity = corpus @ q
    return [
        ModelHit(ids[i], rank, float(affinity[i]))
        for rank, i in enumerate(top_k(ids, affinity, skip, k), start=1)
    ]
