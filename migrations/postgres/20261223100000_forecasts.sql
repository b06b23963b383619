-- Forecasts and their record (issue 29).
-- What the prediction from each reading forecast for the shift after it: the
-- penetration below the reading's depth (m, positive down) and its band's p10 and
-- p90 likewise; the last prediction stored from the reading. The forecast in force
-- at a shift's start is that of the latest counted reading at or before it.
CREATE TABLE forecasts (
    reading_id  BIGINT PRIMARY KEY REFERENCES readings (id),
    predicted_m DOUBLE PRECISION NOT NULL,
    p10_m       DOUBLE PRECISION,
    p90_m       DOUBLE PRECISION
);
-- Each scored shift (UTC µs), once a reading has passed its end: its forecast, the
-- penetration the readings show and that of the shift before it.
CREATE TABLE forecast_shifts (
    site_id       TEXT COLLATE "C" NOT NULL REFERENCES sites (id),
    start_us      BIGINT NOT NULL,
    end_us        BIGINT NOT NULL,
    predicted_m   DOUBLE PRECISION NOT NULL,
    actual_m      DOUBLE PRECISION NOT NULL,
    persistence_m DOUBLE PRECISION NOT NULL,
    p10_m         DOUBLE PRECISION,
    p90_m         DOUBLE PRECISION,
    PRIMARY KEY (site_id, start_us)
);
