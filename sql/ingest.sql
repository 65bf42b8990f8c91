-- name: clip_state -> rows
-- What the database knows of every clip, to decide what an ingest has to do.
SELECT clip_id, sha256, frames_file, source_path, fps, file_size, file_mtime_ns, file_inode
FROM clips;

-- name: skeleton_of -> rows
-- The stored skeleton of a subject, if any.
SELECT content_hash, bone_order, source_path FROM skeletons WHERE subject = $subject;

-- name: insert_skeletons -> write
-- New subjects' skeletons, bones and DOF layouts, from the staged Arrow tables.
INSERT INTO skeletons BY NAME SELECT *, now()::TIMESTAMP AS ingested_at FROM staged_skeletons;
INSERT INTO skeleton_bones BY NAME SELECT * FROM staged_bones;
INSERT INTO skeleton_dofs BY NAME SELECT * FROM staged_dofs;

-- name: replace_clips -> write
-- The staged clips replace any rows of the same clip_id (after remove.sql's drop_derived
-- of them: everything computed from the old file's frames); failures are forgotten.
DELETE FROM clips WHERE clip_id IN (SELECT clip_id FROM staged_clips);
INSERT INTO clips BY NAME SELECT *, now()::TIMESTAMP AS ingested_at FROM staged_clips;
DELETE FROM ingest_failures WHERE source_path IN (SELECT source_path FROM staged_clips);

-- name: stored_pairings -> rows
-- The path, subject and ASF of every stored AMC clip: how a file was paired when it went in.
SELECT source_path, subject, asf_path FROM clips WHERE coalesce(format, 'amc') = 'amc';

-- name: failed_paths -> column
-- The paths whose last ingest failed.
SELECT source_path FROM ingest_failures;

-- name: clear_failure -> write
-- A path found unchanged since its clip went in: an older failure of it no longer holds.
DELETE FROM ingest_failures WHERE source_path = $source_path;

-- name: record_failure -> write
-- Remember why a path could not be ingested.
INSERT OR REPLACE INTO ingest_failures VALUES ($source_path, $line, $message, now()::TIMESTAMP);

-- name: set_fps -> write
-- A new frame rate for an unchanged file (from --fps or a clips CSV).
UPDATE clips SET fps = $fps WHERE clip_id = $clip_id;

-- name: forget_labels -> write
-- Labels of a clip id whose motion came from another file: they named that motion.
DELETE FROM labels WHERE clip_id = $clip_id;

-- name: set_file_stats -> write
-- Record what an unchanged file looks like now (after a hash proved its content the same).
UPDATE clips SET file_size = $size, file_mtime_ns = $mtime_ns, file_inode = $inode
WHERE clip_id = $clip_id;

-- name: stored_subjects -> rows
-- Every stored subject's skeleton: what a new file of that subject must match, and the
-- sha256 of the file it was read from (an ASF edited in place no longer has it).
SELECT subject, content_hash, bone_order, source_path, sha256 FROM skeletons;

-- name: subject_clip_count -> value
-- How many stored clips a subject has.
SELECT count(*) FROM clips WHERE subject = $subject;

-- name: replace_skeleton -> write
-- An edited ASF adopted for its subject (ingest --replace): the staged rows replace the
-- subject's skeleton, and what was computed from its clips' features with the old one goes
-- (bone axes and lengths feed the features). The frames stay: the adopted skeleton has the
-- DOFs they were read with.
DELETE FROM frame_codes WHERE clip_id IN (SELECT clip_id FROM clips WHERE subject = $subject);
DELETE FROM motion_strings WHERE clip_id IN (SELECT clip_id FROM clips WHERE subject = $subject);
DELETE FROM pose_histograms WHERE clip_id IN (SELECT clip_id FROM clips WHERE subject = $subject);
DELETE FROM scores WHERE clip_id IN (SELECT clip_id FROM clips WHERE subject = $subject);
DELETE FROM predictions WHERE clip_id IN (SELECT clip_id FROM clips WHERE subject = $subject);
DELETE FROM clip_vectors WHERE clip_id IN (SELECT clip_id FROM clips WHERE subject = $subject);
DELETE FROM segments WHERE clip_id IN (SELECT clip_id FROM clips WHERE subject = $subject);
DELETE FROM neighbors WHERE clip_id IN (SELECT clip_id FROM clips WHERE subject = $subject)
    OR neighbor_id IN (SELECT clip_id FROM clips WHERE subject = $subject);
DELETE FROM skeleton_dofs WHERE subject = $subject;
DELETE FROM skeleton_bones WHERE subject = $subject;
DELETE FROM skeletons WHERE subject = $subject;
INSERT INTO skeletons BY NAME SELECT *, now()::TIMESTAMP AS ingested_at FROM staged_skeletons;
INSERT INTO skeleton_bones BY NAME SELECT * FROM staged_bones;
INSERT INTO skeleton_dofs BY NAME SELECT * FROM staged_dofs;
