-- Forecasts and their record (issue 29).
-- What the prediction from each reading forecast for the shift after it: the
-- penetration below the reading's depth (m, positive down) and its band's p10 and
-- p90 likewise; the last prediction stored from the reading. The forecast in force
-- at a shift's start is that of the latest counted reading at or before it.
CREATE TABLE forecasts (
    reading_id  INTEGER PRIMARY KEY REFERENCES readings (id),
    predicted_m REAL NOT NULL,
    p10_m       REAL,
    p90_m       REAL
);
-- Each scored shift (UTC µs), once a reading has passed its end: its forecast, the
-- penetration the readings show and that of the shift before it.
CREATE TABLE forecast_shifts (
    site_id       TEXT NOT NULL REFERENCES sites (id),
    start_us      INTEGER NOT NULL,
    end_us        INTEGER NOT NULL,
    predicted_m   REAL NOT NULL,
    actual_m      REAL NOT NULL,
    persistence_m REAL NOT NULL,
    p10_m         REAL,
    p90_m         REAL,
    PRIMARY KEY (site_id, start_us)
);
