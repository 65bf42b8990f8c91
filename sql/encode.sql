-- name: delete_codes -> write
-- Encoding a clip again with a codebook replaces its codes, strings and histograms.
DELETE FROM frame_codes WHERE codebook_id = $codebook_id
    AND clip_id IN (SELECT clip_id FROM staged_clip_ids);
DELETE FROM motion_strings WHERE codebook_id = $codebook_id
    AND clip_id IN (SELECT clip_id FROM staged_clip_ids);
DELETE FROM pose_histograms WHERE codebook_id = $codebook_id
    AND clip_id IN (SELECT clip_id FROM staged_clip_ids);

-- name: insert_codes -> write
-- Deepest greedy code of every staged feature vector, through the tsvq_encode UDF.
INSERT INTO frame_codes
SELECT clip_id, frame, $codebook_id, $part, $level, tsvq_encode($codebook_id, $part, vector)
FROM staged_features;

-- name: insert_strings -> write
-- Run-length collapse of the codes at each requested level, with window functions: a run
-- starts where the level's code differs from the previous frame's.
INSERT INTO motion_strings
WITH levels AS (SELECT unnest($levels::INTEGER[]) AS level),
coded AS (
    SELECT fc.clip_id, fc.part, l.level, fc.frame,
           fc.code >> (fc.level - l.level) AS symbol
    FROM frame_codes fc CROSS JOIN levels l
    WHERE fc.codebook_id = $codebook_id AND fc.part IN (SELECT unnest($parts::VARCHAR[]))
      AND fc.clip_id IN (SELECT clip_id FROM staged_clip_ids) AND l.level <= fc.level
),
flagged AS (
    SELECT *, CASE WHEN symbol IS DISTINCT FROM lag(symbol) OVER w THEN 1 ELSE 0 END AS starts
    FROM coded
    WINDOW w AS (PARTITION BY clip_id, part, level ORDER BY frame)
),
runs AS (
    SELECT *, sum(starts) OVER (PARTITION BY clip_id, part, level ORDER BY frame
                                ROWS UNBOUNDED PRECEDING) AS run
    FROM flagged
),
collapsed AS (
    SELECT clip_id, part, level, run, any_value(symbol) AS symbol,
           min(frame) AS run_start, count(*)::INTEGER AS run_length
    FROM runs GROUP BY clip_id, part, level, run
)
SELECT clip_id, $codebook_id, part, level,
       list(symbol ORDER BY run), list(run_start ORDER BY run), list(run_length ORDER BY run)
FROM collapsed
GROUP BY clip_id, part, level;

-- name: insert_histograms -> write
-- Codeword counts per clip, part and level, every level derived from the one deep code.
INSERT INTO pose_histograms
WITH levels AS (SELECT unnest($levels::INTEGER[]) AS level)
SELECT fc.clip_id, $codebook_id, l.level, fc.part, fc.code >> (fc.level - l.level) AS code,
       count(*)::INTEGER AS count,
       count(*) / sum(count(*)) OVER (PARTITION BY fc.clip_id, fc.part, l.level) AS freq
FROM frame_codes fc CROSS JOIN levels l
WHERE fc.codebook_id = $codebook_id AND fc.clip_id IN (SELECT clip_id FROM staged_clip_ids)
  AND l.level <= fc.level
GROUP BY fc.clip_id, l.level, fc.part, fc.code >> (fc.level - l.level);

-- name: encoded_clips -> column
-- Clips that already have codes of a codebook set.
SELECT DISTINCT clip_id FROM frame_codes WHERE codebook_id = $codebook_id;

-- name: insert_staged_codes -> write
-- Deepest greedy codes computed by the encode tasks (the tsvq_encode kernel, in workers).
INSERT INTO frame_codes
SELECT clip_id, frame, $codebook_id, $part, $level, code FROM staged_codes;

-- name: insert_staged_strings -> write
-- Motion strings computed by the encode tasks (the runs insert_strings derives in SQL).
INSERT INTO motion_strings
SELECT clip_id, $codebook_id, part, level, symbols, run_starts, run_lengths FROM staged_strings;
