-- name: frames_view -> write
-- The frames of every ingested clip, read from the Parquet files. The join on
-- (clip_id, sha256) hides files that no committed clip row points to: those of an ingest
-- killed mid-way, or of a clip replaced since; the subject comes from the clip row, not
-- from the folder name, so a subject may hold any character. {frames_glob} is relative to
-- the database's folder: a plain DuckDB client started there resolves it, and a mocapdb
-- connection sets file_search_path to that folder. {scope} is empty, or TEMP: a read-only
-- connection's own views, over the folder of a database copied or renamed since the last
-- write (the stored view still names the old one).
CREATE OR REPLACE {scope} VIEW frames AS
SELECT f.clip_id, c.subject, f.frame, f.pose
FROM read_parquet({frames_glob}, hive_partitioning = false) AS f
JOIN clips AS c ON c.clip_id = f.clip_id AND c.sha256 = f.sha256;

-- name: frames_view_empty -> write
-- Before the first clip there is no Parquet file to read: an empty view of the same shape.
CREATE OR REPLACE {scope} VIEW frames AS
SELECT NULL::VARCHAR AS clip_id, NULL::VARCHAR AS subject, NULL::INTEGER AS frame,
       NULL::DOUBLE[] AS pose
WHERE false;

-- name: frame_values_view -> write
-- Frames in long form: one row per (clip, frame, DOF), named by bone, dof and body part.
CREATE OR REPLACE {scope} VIEW frame_values AS
SELECT f.clip_id, f.frame, d.ordinal, d.bone, d.dof, d.part, f.pose[d.ordinal] AS value
FROM frames AS f
JOIN clips AS c USING (clip_id)
JOIN skeleton_dofs AS d ON d.subject = c.subject;
