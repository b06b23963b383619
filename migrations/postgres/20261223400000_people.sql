-- Issue 32, people: users with roles per site, their sessions, tokens owned by a
-- user with their last use, and who acted in the audit trail.
CREATE TABLE users (
    id            TEXT COLLATE "C" PRIMARY KEY,
    name          TEXT COLLATE "C" NOT NULL UNIQUE,
    email         TEXT,
    -- The argon2id PHC string; NULL: no password sign-in.
    password_hash TEXT,
    -- A JSON object of site id (or "*") to role.
    roles         TEXT NOT NULL,
    created_at    TEXT COLLATE "C" NOT NULL
);

-- Never copied: a copy's users sign in again.
CREATE TABLE sessions (
    hash         BYTEA PRIMARY KEY,
    user_id      TEXT COLLATE "C" NOT NULL REFERENCES users (id) ON DELETE CASCADE,
    csrf         TEXT NOT NULL,
    created_at   TEXT COLLATE "C" NOT NULL,
    last_seen_at TEXT COLLATE "C" NOT NULL
);
CREATE INDEX sessions_by_user ON sessions (user_id);

ALTER TABLE tokens DROP CONSTRAINT tokens_role_check;
ALTER TABLE tokens ADD CONSTRAINT tokens_role_check
    CHECK (role IN ('viewer', 'surveyor', 'engineer', 'admin'));
-- The user it acts for; it dies with them.
ALTER TABLE tokens ADD COLUMN owner TEXT COLLATE "C";
ALTER TABLE tokens ADD COLUMN last_used_at TEXT COLLATE "C";

ALTER TABLE audit ADD COLUMN user_id TEXT COLLATE "C";
ALTER TABLE audit ADD COLUMN user_name TEXT;
