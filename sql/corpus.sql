-- name: skeleton_dofs
-- The pose layout of a subject: (ordinal, bone, dof, part) in pose order.
SELECT ordinal, bone, dof, part FROM skeleton_dofs WHERE subject = $subject ORDER BY ordinal;

-- name: skeleton_bones
-- The bones of a subject with their local axes (degrees) and DOFs.
SELECT bone, axis, axis_order, dofs FROM skeleton_bones WHERE subject = $subject;

-- name: root_order
-- The root's DOF order of a subject.
SELECT root_order FROM skeletons WHERE subject = $subject;

-- name: clip_fps
-- Frame rate of each of a list of clips.
SELECT clip_id, fps FROM clips WHERE clip_id IN (SELECT unnest($clip_ids));
