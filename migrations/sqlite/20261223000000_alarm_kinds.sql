-- Issue 31: the kinds `sinking_rate`, `tilt_rate`, `stuck` and `overshoot`. SQLite
-- cannot change a CHECK, so `alerts` is rebuilt under its own name; its events
-- keep pointing at it: the foreign keys are checked at commit, once every alert
-- is back.
PRAGMA defer_foreign_keys = ON;
CREATE TABLE alerts_copy AS SELECT * FROM alerts;
DROP TABLE alerts;
CREATE TABLE alerts (
    id                 INTEGER PRIMARY KEY AUTOINCREMENT,
    site_id            TEXT NOT NULL REFERENCES sites (id),
    kind               TEXT NOT NULL CHECK (kind IN ('ks_high', 'sudden_sinking', 'tilt', 'stale',
                           'sinking_rate', 'tilt_rate', 'stuck', 'overshoot')),
    alert_limit        REAL NOT NULL,
    raised_at          TEXT NOT NULL,
    raised_value       REAL NOT NULL,
    raised_reading_id  INTEGER REFERENCES readings (id),
    message            TEXT NOT NULL,
    cleared_at         TEXT,
    cleared_value      REAL,
    cleared_reading_id INTEGER REFERENCES readings (id),
    level              TEXT NOT NULL DEFAULT 'red' CHECK (level IN ('amber', 'red')),
    level_since        TEXT,
    level_value        REAL,
    level_reading_id   INTEGER REFERENCES readings (id),
    acknowledged_at    TEXT,
    acknowledged_by    TEXT,
    acknowledged_comment TEXT,
    next_reminder_us   INTEGER
);
INSERT INTO alerts (id, site_id, kind, alert_limit, raised_at, raised_value, raised_reading_id,
                    message, cleared_at, cleared_value, cleared_reading_id, level, level_since,
                    level_value, level_reading_id, acknowledged_at, acknowledged_by,
                    acknowledged_comment, next_reminder_us)
    SELECT id, site_id, kind, alert_limit, raised_at, raised_value, raised_reading_id,
           message, cleared_at, cleared_value, cleared_reading_id, level, level_since,
           level_value, level_reading_id, acknowledged_at, acknowledged_by,
           acknowledged_comment, next_reminder_us
    FROM alerts_copy;
DROP TABLE alerts_copy;
CREATE UNIQUE INDEX alerts_one_open ON alerts (site_id, kind) WHERE cleared_at IS NULL;
CREATE INDEX alerts_by_site ON alerts (site_id, id);
CREATE INDEX alerts_reminders_due ON alerts (next_reminder_us) WHERE next_reminder_us IS NOT NULL;
