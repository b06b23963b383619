-- Long histories (issue 21). What the charts draw of each reading, computed once:
-- `ks` and `excavated_total_m3` with the site revision the reading was stored with
-- (`ks` NULL where the model gives no finite value). `derived` is 0 until they are
-- computed: readings stored before this, and those after a late reading or a void
-- (whose volumes change what later readings hold), are computed in the
-- background, in batches.
ALTER TABLE readings ADD COLUMN derived BIGINT NOT NULL DEFAULT 0;
ALTER TABLE readings ADD COLUMN ks DOUBLE PRECISION;
ALTER TABLE readings ADD COLUMN excavated_total_m3 DOUBLE PRECISION;
CREATE INDEX readings_to_derive ON readings (site_id, taken_at_us, id)
    WHERE derived = 0 AND void_at IS NULL;
-- A chart's window in one index range, without the rows themselves.
CREATE INDEX readings_charted ON readings (site_id, taken_at_us, depth_m, ks, excavated_total_m3)
    WHERE void_at IS NULL;

-- A site's automatic re-fit (`recalibrate_every_readings`), due since `due_us`,
-- run in the background by whichever process claims it (`claim_id` until
-- `claim_until_us`, UTC µs); deleted when its fit is stored.
CREATE TABLE refits (
    site_id        TEXT COLLATE "C" PRIMARY KEY REFERENCES sites (id),
    due_us         BIGINT NOT NULL,
    requested_by   TEXT NOT NULL,
    claim_id       TEXT COLLATE "C",
    claim_until_us BIGINT
);
