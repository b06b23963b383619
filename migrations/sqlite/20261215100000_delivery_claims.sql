-- Issue 16: the claim of the process trying a delivery (several may serve one
-- PostgreSQL database; the SQLite store keeps the same rule): its worker's id, and
-- until when (UTC µs) the claim holds unless renewed. Released with each try.
ALTER TABLE deliveries ADD COLUMN claim_id TEXT;
ALTER TABLE deliveries ADD COLUMN claim_until_us INTEGER;
