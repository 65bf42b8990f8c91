-- name: drop_set -> write
-- A codebook set, its trees and what was encoded with it go: before a set of the same id
-- replaces it (what was encoded with it no longer matches: neighbour lists are kept up to
-- date incrementally on the promise that no row outlives the strings it was computed
-- from), or for good (a re-trained model's sets it no longer has: left behind, they would
-- look like a user's own).
DELETE FROM frame_codes WHERE codebook_id = $codebook_id;
DELETE FROM motion_strings WHERE codebook_id = $codebook_id;
DELETE FROM neighbors WHERE codebook_id = $codebook_id;
DELETE FROM subclip_index WHERE codebook_id = $codebook_id;
DELETE FROM pose_histograms WHERE codebook_id = $codebook_id;
DELETE FROM codebooks WHERE codebook_id = $codebook_id;
DELETE FROM codebook_sets WHERE codebook_id = $codebook_id;

-- name: insert_set -> write
-- The staged set and its trees (after drop_set of its id, in the same transaction).
INSERT INTO codebook_sets BY NAME SELECT *, now()::TIMESTAMP AS created_at FROM staged_set;
INSERT INTO codebooks BY NAME SELECT * FROM staged_nodes;

-- name: codebook_ids -> column
-- Every stored codebook set, by name.
SELECT codebook_id FROM codebook_sets ORDER BY 1;

-- name: codebook_set -> row
-- One codebook set's row.
SELECT * FROM codebook_sets WHERE codebook_id = $codebook_id;

-- name: set_stamp -> value
-- When a codebook set was (re)fitted: a cached tree is stale when this changes.
SELECT created_at FROM codebook_sets WHERE codebook_id = $codebook_id;

-- name: tree_nodes -> arrow
-- The nodes of one part's tree, enough to rebuild it.
SELECT level, node, centroid, n_vectors FROM codebooks
WHERE codebook_id = $codebook_id AND part = $part;
