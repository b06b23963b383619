-- Issue 31: an SMS channel's event goes to each number in a delivery of its own
-- (retried, failed and listed apart): `recipient` is its number, '' for the
-- delivery of a webhook or of a channel's whole list (which, for SMS, its first try
-- turns into the deliveries of each number). And an email channel's daily report is
-- an event of its own, of no alert (`report.daily`, kind `daily_report`).
ALTER TABLE deliveries ADD COLUMN recipient TEXT COLLATE "C" NOT NULL DEFAULT '';
ALTER TABLE deliveries DROP CONSTRAINT deliveries_event_id_webhook_id_key;
ALTER TABLE deliveries ADD CONSTRAINT deliveries_event_webhook_recipient_key
    UNIQUE (event_id, webhook_id, recipient);
ALTER TABLE events ALTER COLUMN alert_id DROP NOT NULL;
ALTER TABLE events DROP CONSTRAINT events_type_check;
ALTER TABLE events ADD CONSTRAINT events_type_check CHECK (type IN ('alert.raised',
    'alert.escalated', 'alert.deescalated', 'alert.cleared', 'alert.acknowledged',
    'alert.reminder', 'report.daily'));
