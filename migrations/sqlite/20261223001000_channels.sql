-- Issue 31: channels beside webhooks (chat robots, an SMS gateway), receivers of
-- the same outbox: a row of `webhooks` with its kind and settings (JSON of
-- `ChannelSettings`); NULL for a webhook. Its secret, if any, is `secret`, sealed
-- as a webhook's (an empty text for none).
ALTER TABLE webhooks ADD COLUMN channel TEXT;
ALTER TABLE webhooks ADD COLUMN channel_settings TEXT;
