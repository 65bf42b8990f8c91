-- name: csv_columns -> column
-- Column names of a CSV file, as DuckDB's sniffer sees them.
SELECT column_name FROM (DESCRIBE SELECT * FROM read_csv($path, header = true));

-- name: delete_source -> write
-- Re-importing a source replaces it.
DELETE FROM labels WHERE source = $source;

-- name: unknown_clips -> column
-- Staged label rows whose clip is not in the corpus.
SELECT clip_id FROM staged_labels WHERE clip_id NOT IN (SELECT clip_id FROM clips) ORDER BY 1;

-- name: insert_known -> write
-- The staged rows of known clips.
INSERT INTO labels SELECT DISTINCT clip_id, label, $source FROM staged_labels
WHERE clip_id IN (SELECT clip_id FROM clips);

-- name: read_labels -> arrow
-- (clip_id, label) rows of a CSV; the column names are checked against its header and
-- quoted as identifiers by the caller (they cannot be bound).
SELECT CAST({clip_column} AS VARCHAR) AS clip_id, CAST({label_column} AS VARCHAR) AS label
FROM read_csv($path, header = true, all_varchar = true)
WHERE {clip_column} IS NOT NULL AND {label_column} IS NOT NULL
  AND trim({clip_column}) <> '' AND trim({label_column}) <> '';

-- name: blank_label_rows -> column
-- Line numbers (the header is line 1) of the CSV's rows without a clip id or a label: left
-- out of the import and reported. read_csv keeps the file's row order.
SELECT line FROM (
    SELECT row_number() OVER () + 1 AS line, {clip_column} AS clip, {label_column} AS label
    FROM read_csv($path, header = true, all_varchar = true)
) WHERE clip IS NULL OR label IS NULL OR trim(clip) = '' OR trim(label) = ''
ORDER BY line;

-- name: conflicting_labels -> column
-- Staged clips given more than one label.
SELECT clip_id FROM staged_labels GROUP BY clip_id HAVING count(DISTINCT label) > 1;

-- name: source_size -> value
-- How many labels a source holds.
SELECT count(*) FROM labels WHERE source = $source;

-- name: label_changes -> row
-- How the staged labels of stored clips differ from the label set $source: clips only in
-- the staged rows (added), only in the set (removed), in both with another label (changed).
WITH new AS (
    SELECT DISTINCT clip_id, label FROM staged_labels WHERE clip_id IN (SELECT clip_id FROM clips)
), old AS (SELECT clip_id, label FROM labels WHERE source = $source)
SELECT (SELECT count(*) FROM new WHERE clip_id NOT IN (SELECT clip_id FROM old)) AS added,
       (SELECT count(*) FROM old WHERE clip_id NOT IN (SELECT clip_id FROM new)) AS removed,
       (SELECT count(*) FROM new JOIN old USING (clip_id) WHERE new.label <> old.label)
           AS changed;
