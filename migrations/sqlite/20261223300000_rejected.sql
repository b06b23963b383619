-- Issue 30: what a feed (MQTT, the drop folder) could not store for good, kept
-- for `GET …/rejected`: the error as the JSON a POST would have answered, and
-- the payload's first 4 KB.
CREATE TABLE rejected (
    id      INTEGER PRIMARY KEY AUTOINCREMENT,
    site_id TEXT NOT NULL REFERENCES sites (id),
    at      TEXT NOT NULL,
    source  TEXT NOT NULL,
    origin  TEXT NOT NULL,
    error   TEXT NOT NULL,
    payload TEXT NOT NULL
);
CREATE INDEX rejected_by_site ON rejected (site_id, id);
