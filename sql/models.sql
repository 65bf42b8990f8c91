-- name: replace_model -> write
-- A trained model replaces any model of the same name (its old labels go with it).
DELETE FROM scores WHERE model = $model;
DELETE FROM predictions WHERE model = $model;
DELETE FROM clip_vectors WHERE model = $model;
DELETE FROM models WHERE model = $model;
INSERT INTO models BY NAME SELECT *, now()::TIMESTAMP AS created_at FROM staged_model;

-- name: replace_labels -> write
-- The staged scores, predictions and vectors of a batch of clips replace that model's
-- earlier ones.
DELETE FROM scores WHERE model = $model
    AND clip_id IN (SELECT clip_id FROM staged_predictions);
DELETE FROM predictions WHERE model = $model
    AND clip_id IN (SELECT clip_id FROM staged_predictions);
INSERT INTO scores SELECT clip_id, $model, method, label, score FROM staged_scores;
INSERT INTO predictions BY NAME
SELECT clip_id, $model AS model, label, best_label, confidence, novelty,
       now()::TIMESTAMP AS predicted_at
FROM staged_predictions;
DELETE FROM clip_vectors WHERE model = $model
    AND clip_id IN (SELECT clip_id FROM staged_predictions);
INSERT INTO clip_vectors SELECT clip_id, $model, vector FROM staged_predictions
WHERE vector IS NOT NULL;

-- name: unlabelled_clips -> column
-- Clips with no prediction of the model made since they were (re-)ingested.
SELECT c.clip_id FROM clips c
WHERE NOT EXISTS (SELECT 1 FROM predictions p WHERE p.clip_id = c.clip_id
                  AND p.model = $model AND p.predicted_at >= c.ingested_at)
ORDER BY c.clip_id;

-- name: replace_segments -> write
-- The staged segments replace the model's earlier segments of those clips.
DELETE FROM segments WHERE model = $model
    AND clip_id IN (SELECT clip_id FROM staged_segment_clips);
-- BY NAME: the staged rows may carry best_label and novelty (the open-set decision's
-- evidence); without them those columns stay NULL.
INSERT INTO segments BY NAME SELECT *, $model AS model FROM staged_segments;

-- name: unsegmented_long_clips -> column
-- Long clips (over $min_s seconds) with no segments of the model, or not since their
-- current frames were labelled (a clip that still needs its prediction needs segments too).
SELECT c.clip_id FROM clips c
WHERE c.n_frames / c.fps > $min_s
  AND (NOT EXISTS (SELECT 1 FROM segments s WHERE s.clip_id = c.clip_id AND s.model = $model)
       OR NOT EXISTS (SELECT 1 FROM predictions p WHERE p.clip_id = c.clip_id
                      AND p.model = $model AND p.predicted_at >= c.ingested_at))
ORDER BY c.clip_id;

-- name: model_labels_source -> value
-- The label source a model was trained on (NULL: every source).
SELECT labels_source FROM models WHERE model = $model;

-- name: model_names -> column
-- Every stored model, by name.
SELECT model FROM models ORDER BY 1;

-- name: model_row -> row
-- One model's row.
SELECT * FROM models WHERE model = $model;

-- name: model_trust -> row
-- A model's open-set threshold and calibration (JSON), for reports.
SELECT novelty_threshold, calibration FROM models WHERE model = $model;

-- name: delete_segments -> write
-- The model's segments of the staged clips go (they were segmented into nothing).
DELETE FROM segments WHERE model = $model
    AND clip_id IN (SELECT clip_id FROM staged_segment_clips);

-- name: codebook_owner -> value
-- The model one of whose trees is this codebook set (NULL: none).
SELECT min(model) FROM models WHERE list_contains(codebook_ids, $codebook_id);
