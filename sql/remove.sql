-- name: clip_sources -> rows
-- Every clip's id and the path of the file it was ingested from, by id.
SELECT clip_id, source_path, sha256 FROM clips ORDER BY clip_id;

-- name: drop_derived -> write
-- Every row computed from the frames of the clips in {ids} (a staged table of clip_id):
-- codes, strings, histograms, scores, predictions, clip vectors and segments. A neighbour
-- list that named one of them goes whole (per codebook level), so that the job ranks that
-- clip again rather than keep a list one short. An ingest that replaces clips and a
-- removal both start here: one list of what depends on a clip's frames.
DELETE FROM neighbors AS n WHERE n.clip_id IN (SELECT clip_id FROM {ids})
    OR EXISTS (SELECT 1 FROM neighbors AS m
               WHERE m.clip_id = n.clip_id AND m.codebook_id = n.codebook_id
                 AND m.level = n.level AND m.neighbor_id IN (SELECT clip_id FROM {ids}));
DELETE FROM frame_codes WHERE clip_id IN (SELECT clip_id FROM {ids});
DELETE FROM motion_strings WHERE clip_id IN (SELECT clip_id FROM {ids});
DELETE FROM pose_histograms WHERE clip_id IN (SELECT clip_id FROM {ids});
DELETE FROM scores WHERE clip_id IN (SELECT clip_id FROM {ids});
DELETE FROM predictions WHERE clip_id IN (SELECT clip_id FROM {ids});
DELETE FROM clip_vectors WHERE clip_id IN (SELECT clip_id FROM {ids});
DELETE FROM segments WHERE clip_id IN (SELECT clip_id FROM {ids});

-- name: remove_clips -> write
-- The staged clips' rows and labels, after drop_derived of them. Models and codebook sets
-- keep the ids they were fitted on: they describe the fit, not today's corpus.
DELETE FROM labels WHERE clip_id IN (SELECT clip_id FROM staged_removals);
DELETE FROM clips WHERE clip_id IN (SELECT clip_id FROM staged_removals);

-- name: models_trained_on -> rows
-- (model, how many of the clips $ids it was trained on), for the models trained on any.
SELECT model, len(list_intersect(training_clips, $ids)) AS n FROM models
WHERE len(list_intersect(training_clips, $ids)) > 0 ORDER BY model;
