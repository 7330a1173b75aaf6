-- bridgewatch schema, version 2: the webhook outbox's clocks (docs/storage.md, docs/webhooks.md).
-- created_ns was the alarm's DATA time (the simulator's 2014 clock, a replay's recording time)
-- while delivered_ns and next_attempt_ns are WALL time, so "oldest pending" and delivery delays
-- mixed two clocks. From this version created_ns is the wall-clock time the row was queued, and
-- the alarm transition's data time has its own column. Rows written before this migration keep
-- their created_ns (data time, unrecoverable as wall time) and get it copied into data_ns.
ALTER TABLE webhook_outbox ADD COLUMN data_ns INTEGER;
UPDATE webhook_outbox SET data_ns = created_ns;
