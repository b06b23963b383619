-- Issue 32, people: users with roles per site, their sessions, tokens owned by a
-- user with their last use, and who acted in the audit trail.
CREATE TABLE users (
    id            TEXT PRIMARY KEY,
    name          TEXT NOT NULL UNIQUE,
    email         TEXT,
    -- The argon2id PHC string; NULL: no password sign-in.
    password_hash TEXT,
    -- A JSON object of site id (or "*") to role.
    roles         TEXT NOT NULL,
    created_at    TEXT NOT NULL
);

-- Never copied: a copy's users sign in again.
CREATE TABLE sessions (
    hash         BLOB PRIMARY KEY,
    user_id      TEXT NOT NULL REFERENCES users (id) ON DELETE CASCADE,
    csrf         TEXT NOT NULL,
    created_at   TEXT NOT NULL,
    last_seen_at TEXT NOT NULL
);
CREATE INDEX sessions_by_user ON sessions (user_id);

-- The role check gains `surveyor`, which SQLite changes only by rebuilding.
CREATE TABLE tokens_people (
    id           TEXT PRIMARY KEY,
    name         TEXT NOT NULL,
    role         TEXT NOT NULL CHECK (role IN ('viewer', 'surveyor', 'engineer', 'admin')),
    hash         BLOB NOT NULL,
    created_at   TEXT NOT NULL,
    revoked_at   TEXT,
    sites        TEXT,
    -- The user it acts for; it dies with them.
    owner        TEXT,
    last_used_at TEXT
);
INSERT INTO tokens_people (id, name, role, hash, created_at, revoked_at, sites)
    SELECT id, name, role, hash, created_at, revoked_at, sites FROM tokens;
DROP TABLE tokens;
ALTER TABLE tokens_people RENAME TO tokens;

ALTER TABLE audit ADD COLUMN user_id TEXT;
ALTER TABLE audit ADD COLUMN user_name TEXT;
