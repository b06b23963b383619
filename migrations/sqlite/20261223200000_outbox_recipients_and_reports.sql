-- Issue 31: an SMS channel's event goes to each number in a delivery of its own
-- (retried, failed and listed apart): `recipient` is its number, '' for the
-- delivery of a webhook or of a channel's whole list (which, for SMS, its first try
-- turns into the deliveries of each number). And an email channel's daily report is
-- an event of its own, of no alert (`report.daily`, kind `daily_report`). SQLite
-- cannot change a UNIQUE, a NOT NULL or a CHECK, so the outbox's tables are
-- rebuilt (children first out, parents first in).
CREATE TABLE events_new (
    id         TEXT PRIMARY KEY,
    site_id    TEXT NOT NULL REFERENCES sites (id),
    -- NULL for a daily report.
    alert_id   INTEGER REFERENCES alerts (id),
    type       TEXT NOT NULL CHECK (type IN ('alert.raised', 'alert.escalated',
                   'alert.deescalated', 'alert.cleared', 'alert.acknowledged', 'alert.reminder',
                   'report.daily')),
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
    claim_id        TEXT,
    claim_until_us  INTEGER,
    recipient       TEXT NOT NULL DEFAULT '',
    UNIQUE (event_id, webhook_id, recipient)
);
INSERT INTO deliveries_new (id, event_id, webhook_id, status, attempts, next_attempt_us,
                            created_at, finished_at, claim_id, claim_until_us)
    SELECT id, event_id, webhook_id, status, attempts, next_attempt_us, created_at,
           finished_at, claim_id, claim_until_us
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
