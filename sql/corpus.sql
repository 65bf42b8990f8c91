-- name: skeleton_dofs -> rows
-- The pose layout of a subject: (ordinal, bone, dof, part) in pose order.
SELECT ordinal, bone, dof, part FROM skeleton_dofs WHERE subject = $subject ORDER BY ordinal;

-- name: skeleton_bones -> rows
-- The bones of a subject with their local axes (degrees) and DOFs.
SELECT bone, axis, axis_order, dofs FROM skeleton_bones WHERE subject = $subject;

-- name: root_order -> value
-- The root's DOF order of a subject.
SELECT root_order FROM skeletons WHERE subject = $subject;

-- name: clip_fps -> rows
-- Frame rate of each of a list of clips.
SELECT clip_id, fps FROM clips WHERE clip_id IN (SELECT unnest($clip_ids));

-- name: all_clip_ids -> column
-- Every clip of the corpus, in id order.
SELECT clip_id FROM clips ORDER BY 1;

-- name: user_clip_ids -> column
-- The clip ids a user's own query selects (its text checked to be one SELECT first).
SELECT DISTINCT clip_id FROM ({user_query}) ORDER BY 1;

-- name: all_clip_subjects -> rows
-- (clip_id, subject) of every clip.
SELECT clip_id, subject FROM clips ORDER BY clip_id;

-- name: clip_subjects -> rows
-- (clip_id, subject) of a list of clips.
SELECT clip_id, subject FROM clips WHERE clip_id IN (SELECT unnest($ids)) ORDER BY clip_id;

-- name: frame_files -> column
-- The Parquet file of every committed clip (relative to the frames folder).
SELECT frames_file FROM clips;

-- name: labelled_clips_all -> rows
-- (clip_id, label) of every clip that all label sources agree on.
SELECT clip_id, any_value(label) FROM labels GROUP BY 1 HAVING count(DISTINCT label) = 1
ORDER BY 1;

-- name: labelled_clips_of -> rows
-- (clip_id, label) of every clip of one label source.
SELECT clip_id, label FROM labels WHERE source = $source ORDER BY 1;

-- name: parse_tree -> value
-- A query's parse tree as JSON (DuckDB's json_serialize_sql), to see what it reads.
SELECT json_serialize_sql($query);

-- name: relation_names -> column
-- The tables and views a user's query may read: those of this database.
SELECT lower(table_name) FROM duckdb_tables() WHERE database_name = current_database()
UNION SELECT lower(view_name) FROM duckdb_views() WHERE database_name = current_database()
    AND NOT internal;

-- name: select_clips -> column
-- Clips chosen by structured options (each NULL: no condition), in id order.
SELECT c.clip_id FROM clips c
WHERE ($ids::VARCHAR[] IS NULL OR list_contains($ids::VARCHAR[], c.clip_id))
  AND ($corpus::VARCHAR IS NULL OR c.corpus = $corpus::VARCHAR)
  AND ($subject::VARCHAR IS NULL OR c.subject = $subject::VARCHAR)
  AND ($label::VARCHAR IS NULL OR EXISTS (
        SELECT 1 FROM labels l WHERE l.clip_id = c.clip_id AND l.label = $label::VARCHAR))
ORDER BY 1;

-- name: skeleton_header -> row
-- What a subject's skeletons row says of its format and root.
SELECT format, name, root_order, root_axis, angle_unit, source_path FROM skeletons
WHERE subject = $subject;

-- name: skeleton_joints -> rows
-- Every bone / joint of a subject, in file order, with what forward kinematics needs.
SELECT bone, bone_id, parent, direction, length, axis, axis_order, dofs, "offset", channels,
       end_site
FROM skeleton_bones WHERE subject = $subject ORDER BY bone_id NULLS LAST, bone;

-- name: bone_order -> value
-- The column layout of a subject's stored poses (bones or joints with DOFs, in order).
SELECT bone_order FROM skeletons WHERE subject = $subject;

-- name: clip_export_row -> row
-- What writing a clip back out needs: its skeleton, format, frame rate and pose layout.
SELECT c.subject, c.format, c.fps, s.bone_order FROM clips c JOIN skeletons s USING (subject)
WHERE c.clip_id = $clip_id;

-- name: clip_files -> rows
-- (clip_id, frames file relative to the frames folder, fps, frames) of a list of clips.
SELECT clip_id, frames_file, fps, n_frames FROM clips WHERE clip_id IN (SELECT unnest($clip_ids));
