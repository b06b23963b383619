-- Every back-analysis of a site (issue 17): what it fitted and how well it knows it,
-- for the prediction band. Written in the transaction of the site revision that
-- carries its factors; the latest one of a site is the one its predictions use.
CREATE TABLE calibrations (
    id              INTEGER PRIMARY KEY AUTOINCREMENT,
    site_id         TEXT NOT NULL REFERENCES sites (id),
    site_revision   INTEGER NOT NULL,
    calibrated_at   TEXT NOT NULL,
    blade_factor    REAL NOT NULL,
    friction_factor REAL NOT NULL,
    rms_before_m    REAL NOT NULL,
    rms_after_m     REAL NOT NULL,
    readings_used   INTEGER NOT NULL,
    -- A JSON array of reading ids.
    outliers        TEXT NOT NULL,
    -- Covariance of (ln blade_factor, ln friction_factor), and the readings'
    -- standard deviation about the fitted model (m).
    cov_blade       REAL NOT NULL,
    cov_blade_friction REAL NOT NULL,
    cov_friction    REAL NOT NULL,
    scatter_m       REAL NOT NULL,
    FOREIGN KEY (site_id, site_revision) REFERENCES site_revisions (site_id, revision)
);
CREATE INDEX calibrations_by_site ON calibrations (site_id, id);
