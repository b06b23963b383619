-- Issue 30: a year's import is 841,000 volumes, and the foreign key of
-- `reading_volumes` checked each against `readings` by a trigger of its own (a
-- lookup and a row lock apiece): half of PostgreSQL's work in an import. The
-- only writer of the table (`store::tables::readings`) inserts a reading's
-- volumes in the transaction that inserts the reading, with the id it answered,
-- and no reading is ever deleted. SQLite keeps the key: its check is an index
-- lookup, no trigger.
ALTER TABLE reading_volumes DROP CONSTRAINT reading_volumes_reading_id_fkey;
