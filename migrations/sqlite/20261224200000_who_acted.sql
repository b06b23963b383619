-- Issue 32, who did it: each acknowledgement, silence and void names the person
-- who acted, as they were named then (kept should they be removed).
ALTER TABLE alerts ADD COLUMN acknowledged_user_id TEXT;
ALTER TABLE alerts ADD COLUMN acknowledged_user_name TEXT;
ALTER TABLE silences ADD COLUMN created_user_id TEXT;
ALTER TABLE silences ADD COLUMN created_user_name TEXT;
ALTER TABLE readings ADD COLUMN void_user_id TEXT;
ALTER TABLE readings ADD COLUMN void_user_name TEXT;
