-- name: predicted_classes -> arrow
-- Predicted classes per corpus
SELECT c.corpus, p.label, count(*) AS clips, round(avg(p.confidence), 2) AS confidence
FROM predictions p JOIN clips c USING (clip_id) WHERE p.model = $model
GROUP BY ALL ORDER BY c.corpus, clips DESC LIMIT 12;

-- name: longest_clip_segments -> arrow
-- Segments of the longest clip (two-stage segmenter)
SELECT clip_id, first_frame, last_frame, label, round(score, 2) AS score FROM segments
WHERE model = $model AND clip_id = (SELECT clip_id FROM clips
ORDER BY n_frames DESC, clip_id LIMIT 1) ORDER BY first_frame LIMIT 8;

-- name: one_clip_neighbours -> arrow
-- Nearest neighbours of one clip (neighbors table)
SELECT clip_id, rank, neighbor_id, round(srp, 1) AS srp FROM neighbors
WHERE codebook_id = $model || ':strings' AND clip_id = (SELECT min(clip_id) FROM neighbors
WHERE codebook_id = $model || ':strings') ORDER BY rank LIMIT 5;

-- name: clips_like_a_squat -> arrow
-- Clips like the first squat of actor mm, by the model's clip vectors
SELECT m.clip_id, round(list_dot_product(q.vector, m.vector), 3) AS affinity
FROM clip_vectors q JOIN clip_vectors m USING (model) WHERE q.model = $model
AND q.clip_id = (SELECT min(clip_id) FROM clips WHERE clip_id LIKE 'HDM_mm_squat%')
AND m.clip_id <> q.clip_id ORDER BY affinity DESC LIMIT 5;

-- name: where_a_motion_occurs -> arrow
-- Where does a motion like frames 100-400 of the longest clip occur (sub-clip index)
SELECT unnest(subclip_search($model || ':strings', 12, motion_query(q.clip_id, 100, 400,
$model || ':strings', 12), q.clip_id, 5), recursive := true) FROM (SELECT clip_id
FROM clips ORDER BY n_frames DESC, clip_id LIMIT 1) q;
