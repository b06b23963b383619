-- Issue 13: alarm levels (amber beside red), acknowledgement, reminders and
-- silences. Timers are rows here, fired by a conditional update, so that a restart
-- (or a second process on the same database) fires each once.

-- The level the open alert is at now, and the value and reading that moved it there.
ALTER TABLE alerts ADD COLUMN level TEXT NOT NULL DEFAULT 'red' CHECK (level IN ('amber', 'red'));
ALTER TABLE alerts ADD COLUMN level_since TEXT;
ALTER TABLE alerts ADD COLUMN level_value REAL;
ALTER TABLE alerts ADD COLUMN level_reading_id INTEGER REFERENCES readings (id);
-- All three set by an acknowledgement, cleared by an escalation.
ALTER TABLE alerts ADD COLUMN acknowledged_at TEXT;
ALTER TABLE alerts ADD COLUMN acknowledged_by TEXT;
ALTER TABLE alerts ADD COLUMN acknowledged_comment TEXT;
-- UTC microseconds of the next `alert.reminder`; NULL while none is due (not red,
-- acknowledged, cleared, or reminders off).
ALTER TABLE alerts ADD COLUMN next_reminder_us INTEGER;
-- Every alert before this was at its one (red) level since its raise.
UPDATE alerts SET level_since = raised_at, level_value = raised_value,
                  level_reading_id = raised_reading_id;
CREATE INDEX alerts_reminders_due ON alerts (next_reminder_us) WHERE next_reminder_us IS NOT NULL;

CREATE TABLE silences (
    id         TEXT PRIMARY KEY,
    site_id    TEXT NOT NULL REFERENCES sites (id),
    -- A JSON array of alert kinds; NULL for all.
    kinds      TEXT,
    reason     TEXT NOT NULL,
    created_by TEXT NOT NULL,
    created_at TEXT NOT NULL,
    until      TEXT NOT NULL,
    -- Set when it is ended early (DELETE).
    ended_at   TEXT,
    ended_by   TEXT,
    -- UTC microseconds when it stops holding: `until`, or when it was ended early.
    ends_us    INTEGER NOT NULL,
    -- 1 once the alerts still open at its end were sent (once).
    end_sent   INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX silences_by_site ON silences (site_id, ends_us);
CREATE INDEX silences_ending ON silences (ends_us) WHERE end_sent = 0;

-- New event types and the `silenced` delivery status: SQLite cannot change a
-- CHECK, so the outbox's tables are rebuilt (children first out, parents first in).
CREATE TABLE events_new (
    id         TEXT PRIMARY KEY,
    site_id    TEXT NOT NULL REFERENCES sites (id),
    alert_id   INTEGER NOT NULL REFERENCES alerts (id),
    type       TEXT NOT NULL CHECK (type IN ('alert.raised', 'alert.escalated',
                   'alert.deescalated', 'alert.cleared', 'alert.acknowledged', 'alert.reminder')),
    kind       TEXT NOT NULL,
    body       TEXT NOT NULL,
    created_at TEXT NOT NULL
);
INSERT INTO events_new SELECT id, site_id, alert_id, type, kind, body, created_at FROM events;

CREATE TABLE deliveries_new (
    id              INTEGER PRIMARY KEY AUTOINCREMENT,
    event_id        TEXT NOT NULL REFERENCES events_new (id),
    webhook_id      TEXT NOT NULL REFERENCES webhooks (id),
    -- `silenced`: stored while a silence held its kind, never sent.
    status          TEXT NOT NULL CHECK (status IN ('pending', 'delivered', 'failed', 'cancelled', 'silenced')),
    attempts        INTEGER NOT NULL DEFAULT 0,
    next_attempt_us INTEGER NOT NULL,
    created_at      TEXT NOT NULL,
    finished_at     TEXT,
    UNIQUE (event_id, webhook_id)
);
INSERT INTO deliveries_new
    SELECT id, event_id, webhook_id, status, attempts, next_attempt_us, created_at, finished_at
    FROM deliveries;

CREATE TABLE delivery_attempts_new (
    delivery_id INTEGER NOT NULL REFERENCES deliveries_new (id),
    attempt     INTEGER NOT NULL,
    started_at  TEXT NOT NULL,
    duration_ms INTEGER NOT NULL,
    status_code INTEGER,
    error       TEXT,
    PRIMARY KEY (delivery_id, attempt)
);
INSERT INTO delivery_attempts_new
    SELECT delivery_id, attempt, started_at, duration_ms, status_code, error FROM delivery_attempts;

DROP TABLE delivery_attempts;
DROP TABLE deliveries;
DROP TABLE events;
-- Renaming rewrites the references to the renamed table.
ALTER TABLE events_new RENAME TO events;
ALTER TABLE deliveries_new RENAME TO deliveries;
ALTER TABLE delivery_attempts_new RENAME TO delivery_attempts;
CREATE INDEX deliveries_due ON deliveries (next_attempt_us) WHERE status = 'pending';
CREATE INDEX deliveries_by_webhook ON deliveries (webhook_id, status);
