-- A chamber's volume at a reading is the one of the latest reading (by `taken_at`)
-- that posted it. With the site and the time beside each volume, one index step
-- finds it; before, every reading of every site with that chamber was read, so a
-- reading took longer the more readings there were.

CREATE TABLE reading_volumes_by_time (
    reading_id   INTEGER NOT NULL REFERENCES readings (id),
    position     INTEGER NOT NULL,
    chamber_id   TEXT NOT NULL,
    excavated_m3 REAL NOT NULL,
    -- The reading's, copied: a reading's site and `taken_at` never change.
    site_id      TEXT NOT NULL,
    taken_at_us  INTEGER NOT NULL,
    PRIMARY KEY (reading_id, chamber_id)
);

INSERT INTO reading_volumes_by_time
    (reading_id, position, chamber_id, excavated_m3, site_id, taken_at_us)
SELECT v.reading_id, v.position, v.chamber_id, v.excavated_m3, r.site_id, r.taken_at_us
FROM reading_volumes v JOIN readings r ON r.id = v.reading_id;

DROP TABLE reading_volumes;
ALTER TABLE reading_volumes_by_time RENAME TO reading_volumes;

CREATE INDEX reading_volumes_in_time_order
    ON reading_volumes (site_id, chamber_id, taken_at_us, reading_id);
