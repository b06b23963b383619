-- Times are RFC 3339 text with the offset they were given in; `taken_at_us` is the
-- same instant as UTC microseconds, which is what readings are ordered by.

CREATE TABLE sites (
    id         TEXT PRIMARY KEY,
    revision   INTEGER NOT NULL,
    created_at TEXT NOT NULL,
    updated_at TEXT NOT NULL
);

-- Every config a site ever had: readings and predictions name the one they used.
CREATE TABLE site_revisions (
    site_id    TEXT NOT NULL REFERENCES sites (id),
    revision   INTEGER NOT NULL,
    config     TEXT NOT NULL,
    created_at TEXT NOT NULL,
    PRIMARY KEY (site_id, revision)
);

CREATE TABLE readings (
    id            INTEGER PRIMARY KEY AUTOINCREMENT,
    site_id       TEXT NOT NULL REFERENCES sites (id),
    site_revision INTEGER NOT NULL,
    client_id     TEXT,
    taken_at      TEXT NOT NULL,
    taken_at_us   INTEGER NOT NULL,
    received_at   TEXT NOT NULL,
    depth_m       REAL NOT NULL,
    tilt_ns_deg   REAL NOT NULL,
    tilt_ew_deg   REAL NOT NULL,
    note          TEXT,
    FOREIGN KEY (site_id, site_revision) REFERENCES site_revisions (site_id, revision),
    UNIQUE (site_id, client_id)
);
CREATE INDEX readings_in_time_order ON readings (site_id, taken_at_us, id);

-- Only the chambers a reading was posted with; a chamber left out keeps its value
-- from the reading before it (by `taken_at`), which is found when needed.
CREATE TABLE reading_volumes (
    reading_id   INTEGER NOT NULL REFERENCES readings (id),
    position     INTEGER NOT NULL,
    chamber_id   TEXT NOT NULL,
    excavated_m3 REAL NOT NULL,
    PRIMARY KEY (reading_id, chamber_id)
);
CREATE INDEX reading_volumes_by_chamber ON reading_volumes (chamber_id, reading_id);

-- The one prediction a site serves, replaced after every reading or plan.
CREATE TABLE predictions (
    site_id       TEXT PRIMARY KEY REFERENCES sites (id),
    reading_id    INTEGER NOT NULL REFERENCES readings (id),
    site_revision INTEGER NOT NULL,
    body          TEXT NOT NULL,
    computed_at   TEXT NOT NULL
);

CREATE TABLE tokens (
    id         TEXT PRIMARY KEY,
    name       TEXT NOT NULL,
    role       TEXT NOT NULL CHECK (role IN ('viewer', 'engineer', 'admin')),
    hash       BLOB NOT NULL,
    created_at TEXT NOT NULL,
    revoked_at TEXT
);
