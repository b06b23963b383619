-- Alerts (issue 4). An alert is one stay of a site in a state, from raise to clear;
-- each raise and clear is an event, and each event is delivered to every webhook
-- of the site that wants its kind. Events and deliveries are written in the
-- transaction of the reading that caused them: the outbox.

CREATE TABLE alerts (
    id                 INTEGER PRIMARY KEY AUTOINCREMENT,
    site_id            TEXT NOT NULL REFERENCES sites (id),
    kind               TEXT NOT NULL CHECK (kind IN ('ks_high', 'sudden_sinking', 'tilt', 'stale')),
    alert_limit        REAL NOT NULL,
    raised_at          TEXT NOT NULL,
    raised_value       REAL NOT NULL,
    raised_reading_id  INTEGER REFERENCES readings (id),
    message            TEXT NOT NULL,
    cleared_at         TEXT,
    cleared_value      REAL,
    cleared_reading_id INTEGER REFERENCES readings (id)
);
-- At most one open state per site and kind, whoever evaluates it.
CREATE UNIQUE INDEX alerts_one_open ON alerts (site_id, kind) WHERE cleared_at IS NULL;
CREATE INDEX alerts_by_site ON alerts (site_id, id);

CREATE TABLE webhooks (
    id         TEXT PRIMARY KEY,
    site_id    TEXT NOT NULL REFERENCES sites (id),
    url        TEXT NOT NULL,
    secret     TEXT NOT NULL,
    -- A JSON array of alert kinds; NULL for all.
    kinds      TEXT,
    created_at TEXT NOT NULL,
    -- Kept after deletion, so that past deliveries still name it.
    deleted_at TEXT
);
CREATE INDEX webhooks_by_site ON webhooks (site_id) WHERE deleted_at IS NULL;

CREATE TABLE events (
    -- Also the payload's `id` and the `webhook-id` header on every try.
    id         TEXT PRIMARY KEY,
    site_id    TEXT NOT NULL REFERENCES sites (id),
    alert_id   INTEGER NOT NULL REFERENCES alerts (id),
    type       TEXT NOT NULL CHECK (type IN ('alert.raised', 'alert.cleared')),
    kind       TEXT NOT NULL,
    -- The exact bytes that are signed and sent.
    body       TEXT NOT NULL,
    created_at TEXT NOT NULL
);

CREATE TABLE deliveries (
    id              INTEGER PRIMARY KEY AUTOINCREMENT,
    event_id        TEXT NOT NULL REFERENCES events (id),
    webhook_id      TEXT NOT NULL REFERENCES webhooks (id),
    status          TEXT NOT NULL CHECK (status IN ('pending', 'delivered', 'failed', 'cancelled')),
    attempts        INTEGER NOT NULL DEFAULT 0,
    -- UTC microseconds; due when pending and not in the future.
    next_attempt_us INTEGER NOT NULL,
    created_at      TEXT NOT NULL,
    finished_at     TEXT,
    UNIQUE (event_id, webhook_id)
);
CREATE INDEX deliveries_due ON deliveries (next_attempt_us) WHERE status = 'pending';
CREATE INDEX deliveries_by_webhook ON deliveries (webhook_id, status);

CREATE TABLE delivery_attempts (
    delivery_id INTEGER NOT NULL REFERENCES deliveries (id),
    attempt     INTEGER NOT NULL,
    started_at  TEXT NOT NULL,
    duration_ms INTEGER NOT NULL,
    -- The receiver's answer, or why there was none (timeout, refused, …).
    status_code INTEGER,
    error       TEXT,
    PRIMARY KEY (delivery_id, attempt)
);
