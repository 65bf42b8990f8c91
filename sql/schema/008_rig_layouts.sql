-- The pose layouts (job.sql's clip_layouts keys) a per-bone model or codebook set reads: those
-- of its training clips, kept with it, so that taking those clips out (mocapdb remove) does not
-- leave it unable to read their rigs. Idempotent: applied at every connect. NULL in rows from
-- before this column: the layouts of the training clips still stored stand in for them.
ALTER TABLE models ADD COLUMN IF NOT EXISTS pose_layouts VARCHAR[];
ALTER TABLE codebook_sets ADD COLUMN IF NOT EXISTS pose_layouts VARCHAR[];
