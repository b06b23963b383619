-- Issue 31: an SMS channel's event goes to each number in a delivery of its own
-- (retried, failed and listed apart): `recipient` is its number, '' for the
-- delivery of a webhook or of a channel's whole list (which, for SMS, its first try
-- turns into the deliveries of each number). SQLite cannot change a UNIQUE, so the
-- deliveries and their tries are rebuilt (children first out, parents first in).
CREATE TABLE deliveries_new (
    id              INTEGER PRIMARY KEY AUTOINCREMENT,
    event_id        TEXT NOT NULL REFERENCES events (id),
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
-- Renaming rewrites the references to the renamed table.
ALTER TABLE deliveries_new RENAME TO deliveries;
ALTER TABLE delivery_attempts_new RENAME TO delivery_attempts;
CREATE INDEX deliveries_due ON deliveries (next_attempt_us) WHERE status = 'pending';
CREATE INDEX deliveries_by_webhook ON deliveries (webhook_id, status);
