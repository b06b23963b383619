-- Each site's counted (not void) readings, kept as readings are stored and voided,
-- so that /metrics and a post that may ask for a re-fit read one row instead of
-- counting the history (a year's count cost a scrape 13 ms a site).
CREATE TABLE reading_counts (
    site_id TEXT COLLATE "C" PRIMARY KEY REFERENCES sites (id),
    counted BIGINT NOT NULL
);
INSERT INTO reading_counts (site_id, counted)
    SELECT site_id, COUNT(*) FROM readings WHERE void_at IS NULL GROUP BY site_id;
