-- bridgewatch central (fleet) schema, version 2: the overview's per-bridge summary, kept in the
-- `sites` row and maintained in the same transaction as each shipment, and the edge identity
-- that detects two edges shipping under one site id. See docs/fleet.md.
--
-- The fleet overview lists every bridge with its open alarms, indicator states and traffic per
-- day. Aggregating those from `alarms` and `vehicle_days` for 1,000 bridges at every request,
-- and building each bridge's JSON from them, was too slow (issue 16: < 200 ms p99); now each
-- shipment recomputes its own bridge's summary from the base tables (fleet_refresh_summary,
-- below) and the overview reads one row per bridge, the JSON parts already as text. The summary
-- is a cache of the base tables, never a second source: fleet_refresh_summary is the only
-- writer and recomputes it from scratch, so a re-shipped or late batch cannot make it drift.

-- How many days of traffic the summary keeps, ending at the bridge's newest vehicle's day. The
-- overview's `days` may not exceed it (the per-bridge traffic route reads `vehicle_days` for
-- longer spans).
CREATE FUNCTION fleet_traffic_window() RETURNS integer
LANGUAGE sql IMMUTABLE PARALLEL SAFE AS $$ SELECT 31 $$;

ALTER TABLE sites
    -- The edge that ships under this site id (its random instance id, kept in the edge's
    -- SQLite). NULL: unclaimed; the next shipment claims it. A shipment from another instance
    -- is refused and recorded below.
    ADD COLUMN edge_instance     text,
    ADD COLUMN conflict_instance text,         -- the last refused instance
    ADD COLUMN conflict_wall_ns  bigint,       -- wall clock of its last refused shipment
    -- The overview's summary (fleet_refresh_summary):
    ADD COLUMN open_alarm_count  integer NOT NULL DEFAULT 0,
    ADD COLUMN open_alarms_json  text NOT NULL DEFAULT '[]',  -- [{rule, bin, state, started_ns}]
    ADD COLUMN indicators_json   text,         -- indicator_states as JSON text
    ADD COLUMN ingest_json       text,         -- ingest as JSON text
    ADD COLUMN traffic_end_day   date,         -- the day of last_data_ns
    -- vehicles per UTC day, fleet_traffic_window() entries, oldest first, the last one
    -- traffic_end_day; empty while the bridge has shipped no vehicle
    ADD COLUMN traffic_counts    bigint[] NOT NULL DEFAULT '{}';

-- Recomputes the summary of one bridge from the base tables (`alarms`, `vehicle_days`, and the
-- `sites` row's own last_data_ns, indicator_states and ingest). Called at the end of every
-- shipment transaction, after its rows; its cost is one bridge's open alarms (partial index)
-- and fleet_traffic_window() primary-key lookups in `vehicle_days`.
CREATE FUNCTION fleet_refresh_summary(site text) RETURNS void
LANGUAGE sql AS $$
UPDATE sites s SET
    open_alarm_count = (SELECT count(*) FROM alarms a
                        WHERE a.site_id = s.site_id AND a.resolved_ns IS NULL),
    open_alarms_json = coalesce(
        (SELECT jsonb_agg(jsonb_build_object('rule', a.rule, 'bin', a.bin, 'state', a.state,
                                             'started_ns', a.started_ns)
                          ORDER BY a.started_ns, a.rule, a.bin)::text
         FROM alarms a WHERE a.site_id = s.site_id AND a.resolved_ns IS NULL), '[]'),
    indicators_json = s.indicator_states::text,
    ingest_json = s.ingest::text,
    traffic_end_day = fleet_day(s.last_data_ns),
    traffic_counts = CASE WHEN s.last_data_ns IS NULL THEN '{}'::bigint[] ELSE ARRAY(
        SELECT coalesce(d.vehicles, 0)
        FROM generate_series(1 - fleet_traffic_window(), 0) AS g(k)
        LEFT JOIN vehicle_days d ON d.site_id = s.site_id AND d.day = fleet_day(s.last_data_ns) + g.k
        ORDER BY g.k) END
WHERE s.site_id = site
$$;

-- The bridges a version-1 database already holds get their summary now.
SELECT fleet_refresh_summary(site_id) FROM sites;
