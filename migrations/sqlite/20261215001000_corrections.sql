-- Issue 12: who posted each reading, readings voided with a reason, and the audit
-- trail of every write.

-- Readings stored before this knew no poster.
ALTER TABLE readings ADD COLUMN recorded_by TEXT NOT NULL DEFAULT 'unknown';
-- All three set when a reading is voided: kept and listed, it counts for nothing.
ALTER TABLE readings ADD COLUMN void_at TEXT;
ALTER TABLE readings ADD COLUMN void_by TEXT;
ALTER TABLE readings ADD COLUMN void_reason TEXT;
-- The reading's, copied, so the volume lookups skip a void reading's volumes
-- without reading its row.
ALTER TABLE reading_volumes ADD COLUMN void INTEGER NOT NULL DEFAULT 0;

CREATE TABLE audit (
    id      INTEGER PRIMARY KEY AUTOINCREMENT,
    -- NULL for what is not of one site (tokens), listed with every site's trail.
    site_id TEXT REFERENCES sites (id),
    at      TEXT NOT NULL,
    by      TEXT NOT NULL,
    action  TEXT NOT NULL,
    target  TEXT NOT NULL,
    detail  TEXT NOT NULL
);
CREATE INDEX audit_by_site ON audit (site_id, id);
