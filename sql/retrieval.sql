-- name: string_columns -> arrow
-- Every clip's full-body motion string at one level of a codebook, as Arrow list columns
-- (no Python object per symbol).
SELECT clip_id, symbols, run_starts, run_lengths FROM motion_strings
WHERE codebook_id = $codebook_id AND level = $level AND part = 'full' ORDER BY clip_id;

-- name: latest_string_codebook -> value
-- The newest codebook set that has full-body motion strings at a level.
SELECT s.codebook_id FROM codebook_sets s
WHERE EXISTS (SELECT 1 FROM motion_strings m WHERE m.codebook_id = s.codebook_id
              AND m.level = $level AND m.part = 'full')
ORDER BY s.created_at DESC LIMIT 1;

-- name: replace_neighbors -> write
-- The staged neighbour lists replace those of the same codebook and level.
DELETE FROM neighbors WHERE codebook_id = $codebook_id AND level = $level;
INSERT INTO neighbors BY NAME SELECT * FROM staged_neighbors;

-- name: neighbor_lists -> arrow
-- The stored neighbour lists of a codebook level, each best first.
SELECT clip_id, neighbor_id, srp, mlm FROM neighbors
WHERE codebook_id = $codebook_id AND level = $level ORDER BY clip_id, rank;

-- name: update_neighbors -> write
-- The staged lists replace those of the staged cleared clips (an incremental refresh: every
-- other list stays as it is).
DELETE FROM neighbors WHERE codebook_id = $codebook_id AND level = $level
    AND clip_id IN (SELECT clip_id FROM staged_cleared);
INSERT INTO neighbors BY NAME SELECT * FROM staged_neighbors;

-- name: replace_subclip_index -> write
-- A rebuilt index replaces the old one of its codebook level.
DELETE FROM subclip_index WHERE codebook_id = $codebook_id AND level = $level;
INSERT INTO subclip_index SELECT $codebook_id, $level, name, ints, texts, now()::TIMESTAMP
FROM staged_index;

-- name: subclip_arrays -> arrow
-- The stored arrays of a sub-clip index (Arrow lists: a stored index is millions of values).
SELECT name, ints, texts FROM subclip_index WHERE codebook_id = $codebook_id AND level = $level;

-- name: subclip_built_at -> value
-- When a codebook level's sub-clip index was last built (no row: never).
SELECT max(built_at) FROM subclip_index WHERE codebook_id = $codebook_id AND level = $level;

-- name: clip_vectors_of -> arrow
-- Every clip's stored vector of a model, in clip order.
SELECT clip_id, vector FROM clip_vectors WHERE model = $model ORDER BY clip_id;

-- name: clip_string -> rows
-- One clip's full-body motion string at one level, with its runs.
SELECT symbols, run_starts, run_lengths FROM motion_strings
WHERE clip_id = $clip_id AND codebook_id = $codebook_id AND level = $level AND part = 'full';

-- name: subclip_index_stale -> value
-- Whether a codebook level's stored sub-clip index no longer holds the clips' strings: a
-- clip with a string re-ingested (replaced) since the build, or a different number of
-- clips with strings (new ones encoded, replaced ones not yet).
SELECT EXISTS (
        SELECT 1 FROM clips c JOIN motion_strings m USING (clip_id)
        WHERE m.codebook_id = $codebook_id AND m.level = $level AND m.part = 'full'
          AND c.ingested_at > (SELECT max(built_at) FROM subclip_index
                               WHERE codebook_id = $codebook_id AND level = $level))
    OR (SELECT count(*) FROM motion_strings
        WHERE codebook_id = $codebook_id AND level = $level AND part = 'full')
       <> (SELECT coalesce(max(len(texts)), 0) FROM subclip_index
           WHERE codebook_id = $codebook_id AND level = $level AND name = 'clip_ids');

-- name: not_stored -> column
-- Those of the clip ids $ids that are no longer clips of the corpus (a sub-clip index read
-- by a reader after `mocapdb remove`, before a writer rebuilt it, still holds them).
SELECT id FROM (SELECT unnest($ids::VARCHAR[]) AS id) WHERE id NOT IN (SELECT clip_id FROM clips)
ORDER BY 1;
