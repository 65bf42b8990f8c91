-- Trained models and what they say about clips. Idempotent.

-- One row per trained model. The estimator is a pickle beside the database
-- (<db stem>_models/), loaded only when its sha256 matches this row.
CREATE TABLE IF NOT EXISTS models (
    model           VARCHAR PRIMARY KEY,
    method          VARCHAR NOT NULL,    -- 'improved', 'D', 'C', 'B', 'A'
    labels_source   VARCHAR,             -- NULL: every label source
    representations VARCHAR[] NOT NULL,
    codebook_ids    VARCHAR[] NOT NULL,  -- the model's TSVQ trees, stored as codebook sets
    classes         VARCHAR[] NOT NULL,
    training_clips  VARCHAR[] NOT NULL,
    params          VARCHAR NOT NULL,    -- JSON
    artifact_file   VARCHAR NOT NULL,    -- relative to the database's folder
    artifact_sha256 VARCHAR NOT NULL,
    fit_seconds     DOUBLE NOT NULL,
    created_at      TIMESTAMP NOT NULL
);

-- Soft scores of every member / fusion stage, per class.
CREATE TABLE IF NOT EXISTS scores (
    clip_id VARCHAR NOT NULL,
    model   VARCHAR NOT NULL,
    method  VARCHAR NOT NULL,
    label   VARCHAR NOT NULL,
    score   DOUBLE NOT NULL,
    PRIMARY KEY (clip_id, model, method, label)
);

-- The improved model's representation of each clip: its histogram pyramids, square-rooted
-- and scaled to unit length, so list_dot_product of two is their Hellinger affinity (1 =
-- identical). Written with the predictions; "find clips like this one" ranks by it.
CREATE TABLE IF NOT EXISTS clip_vectors (
    clip_id VARCHAR NOT NULL,
    model   VARCHAR NOT NULL,
    vector  FLOAT[] NOT NULL,
    PRIMARY KEY (clip_id, model)
);

-- The model's answer per clip.
CREATE TABLE IF NOT EXISTS predictions (
    clip_id      VARCHAR NOT NULL,
    model        VARCHAR NOT NULL,
    label        VARCHAR NOT NULL,
    confidence   DOUBLE NOT NULL,
    predicted_at TIMESTAMP NOT NULL,
    PRIMARY KEY (clip_id, model)
);
