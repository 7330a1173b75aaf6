-- bridgewatch schema: the steer-axle self-calibration (docs/calibration.md, "Between campaigns";
-- docs/storage.md). The factor the daemon's self-calibration had reached when the vehicle was
-- weighed: its reported weights are the stored (campaign-calibrated) strain weights divided by
-- it. The stored weights themselves stay as the campaign's line and factor made them: they are
-- what the monitor's statistics and damage indicators use. NULL: no self-calibration (off, or a
-- row written before this version, or by `bridgewatch replay`).
ALTER TABLE vehicles ADD COLUMN selfcal_factor REAL;
