-- Retrieval results kept as data, so plain DuckDB clients can query similarity too.

-- The k most similar clips of every clip by motion-string SRP at one level of a codebook.
CREATE TABLE IF NOT EXISTS neighbors (
    clip_id     VARCHAR NOT NULL,
    neighbor_id VARCHAR NOT NULL,
    rank        INTEGER NOT NULL,   -- 1 = most similar
    srp         DOUBLE NOT NULL,
    mlm         DOUBLE NOT NULL,
    level       INTEGER NOT NULL,
    codebook_id VARCHAR NOT NULL,
    PRIMARY KEY (clip_id, codebook_id, level, rank)
);

-- Labelled frame ranges inside clips (segmentation of mixed clips by a model).
CREATE TABLE IF NOT EXISTS segments (
    clip_id     VARCHAR NOT NULL,
    first_frame INTEGER NOT NULL,
    last_frame  INTEGER NOT NULL,
    label       VARCHAR NOT NULL,
    score       DOUBLE NOT NULL,
    model       VARCHAR NOT NULL,
    PRIMARY KEY (clip_id, model, first_frame)
);

-- The sub-clip index of a codebook level: one generalized suffix array with LCP over every
-- clip's motion string, stored as its arrays (mocapdb.udfs.subclip.SubclipIndex.to_arrays).
CREATE TABLE IF NOT EXISTS subclip_index (
    codebook_id VARCHAR NOT NULL,
    level       INTEGER NOT NULL,
    name        VARCHAR NOT NULL,
    ints        BIGINT[],
    texts       VARCHAR[],
    built_at    TIMESTAMP NOT NULL,
    PRIMARY KEY (codebook_id, level, name)
);

-- motion_query(clip, first, last, codebook, lvl): the runs of a clip's full-body motion
-- string that overlap frames first..last (1-based, inclusive), as a query string for
-- subclip_search(). NULL when the clip has no string at that codebook level.
CREATE OR REPLACE MACRO motion_query(clip, first_f, last_f, codebook, lvl) AS (
    SELECT list(sym ORDER BY k) FROM (
        SELECT unnest(symbols) AS sym, unnest(run_starts) AS s, unnest(run_lengths) AS n,
               generate_subscripts(symbols, 1) AS k
        FROM motion_strings
        WHERE clip_id = clip AND codebook_id = codebook AND level = lvl AND part = 'full')
    WHERE s <= last_f AND s + n - 1 >= first_f
);
