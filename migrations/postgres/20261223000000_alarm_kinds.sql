-- Issue 31: the kinds `sinking_rate`, `tilt_rate`, `stuck` and `overshoot`.
ALTER TABLE alerts DROP CONSTRAINT alerts_kind_check;
ALTER TABLE alerts ADD CONSTRAINT alerts_kind_check CHECK (kind IN ('ks_high', 'sudden_sinking',
    'tilt', 'stale', 'sinking_rate', 'tilt_rate', 'stuck', 'overshoot'));
