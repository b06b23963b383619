-- Issue 31: who is on duty at a site (`PUT …/duty`): its shifts and their people,
-- as the JSON of `Duty`.
CREATE TABLE duties (
    site_id    TEXT COLLATE "C" PRIMARY KEY REFERENCES sites (id),
    duty       TEXT NOT NULL,
    updated_at TEXT NOT NULL
);
