-- Tokens limited to sites (issue 14): a JSON array of site ids; NULL reaches every
-- site, as every token did before.
ALTER TABLE tokens ADD COLUMN sites TEXT;
