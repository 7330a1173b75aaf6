-- bridgewatch schema, version 1. Plain SQL, embedded by sqlx::migrate!() (see docs/storage.md).
-- Times are INTEGER nanoseconds since the Unix epoch; SI units everywhere; non-finite REALs are
-- stored as NULL (SQLite turns NaN into NULL), arrays as JSON text.

-- One row per weighed vehicle. (lane, time_ns) is the natural key: replaying the same recording
-- gives the same keys, and INSERT ... ON CONFLICT DO NOTHING keeps the first copy.
CREATE TABLE vehicles (
    id                      INTEGER PRIMARY KEY,
    time_ns                 INTEGER NOT NULL,
    lane                    INTEGER NOT NULL,
    speed_mps               REAL,
    spacings_m              TEXT NOT NULL,          -- JSON array, m
    class                   TEXT NOT NULL,
    axle_count              INTEGER NOT NULL,
    temperature_c           REAL,
    strain_axle_loads_n     TEXT NOT NULL,          -- JSON array, N
    strain_gvw_n            REAL,
    strain_reduced_chi2     REAL,
    strain_condition_number REAL,
    strain_regularisation   REAL,
    acc_axle_loads_n        TEXT,                   -- JSON array, N; NULL when no acceleration B-WIM
    acc_gvw_n               REAL,
    acc_reduced_chi2        REAL,
    acc_condition_number    REAL,
    acc_regularisation      REAL,
    free_vibration_hz       REAL,
    flags                   INTEGER NOT NULL,
    truth_id                INTEGER,
    UNIQUE (lane, time_ns)
);
-- Keyset paging and time-range filters walk (time_ns, lane).
CREATE INDEX vehicles_time_lane ON vehicles (time_ns, lane);

-- The signals of an event, one row per vehicle, as a compact little-endian blob (docs/storage.md).
CREATE TABLE event_signals (
    vehicle_id INTEGER PRIMARY KEY REFERENCES vehicles (id) ON DELETE CASCADE,
    format     INTEGER NOT NULL,
    data       BLOB NOT NULL
);

-- Events the engine could not weigh. lane may be unknown; the unique index treats NULL as -1 so
-- a replay does not duplicate lane-less rejects either.
CREATE TABLE rejected_events (
    id       INTEGER PRIMARY KEY,
    start_ns INTEGER NOT NULL,
    end_ns   INTEGER NOT NULL,
    lane     INTEGER,
    reason   TEXT NOT NULL,
    detail   TEXT NOT NULL
);
CREATE UNIQUE INDEX rejected_events_key ON rejected_events (start_ns, ifnull(lane, -1));
CREATE INDEX rejected_events_reason ON rejected_events (reason);

-- Simulator ground truth, for evaluation. Natural key (lane, arrival_ns).
CREATE TABLE truth_vehicles (
    id               INTEGER PRIMARY KEY,
    truth_id         INTEGER NOT NULL,
    arrival_ns       INTEGER NOT NULL,
    lane             INTEGER NOT NULL,
    speed_mps        REAL NOT NULL,
    kind             TEXT NOT NULL,
    class            TEXT NOT NULL,
    axle_loads_n     TEXT NOT NULL,                 -- JSON array, N
    spacings_m       TEXT NOT NULL,                 -- JSON array, m
    gvw_n            REAL NOT NULL,
    temperature_c    REAL NOT NULL,
    stiffness_factor REAL NOT NULL,
    UNIQUE (lane, arrival_ns)
);
CREATE INDEX truth_vehicles_time ON truth_vehicles (arrival_ns);

-- Influence-line calibrations: versioned JSON blobs with metadata; at most one active.
CREATE TABLE calibrations (
    id         INTEGER PRIMARY KEY AUTOINCREMENT,   -- the version number
    created_ns INTEGER NOT NULL,
    label      TEXT NOT NULL,
    metadata   TEXT NOT NULL,                       -- JSON object
    data       TEXT NOT NULL,                       -- JSON document (the influence lines)
    active     INTEGER NOT NULL DEFAULT 0 CHECK (active IN (0, 1))
);
CREATE UNIQUE INDEX calibrations_one_active ON calibrations (active) WHERE active = 1;

-- Indicator snapshots from the monitor, as JSON.
CREATE TABLE indicator_snapshots (
    id      INTEGER PRIMARY KEY,
    time_ns INTEGER NOT NULL,
    data    TEXT NOT NULL
);
CREATE INDEX indicator_snapshots_time ON indicator_snapshots (time_ns);

-- Exactly one row: the monitor's serialisable state and the ingest checkpoint.
CREATE TABLE monitor_state (
    id            INTEGER PRIMARY KEY CHECK (id = 1),
    state         TEXT NOT NULL,                    -- JSON
    last_seq      INTEGER,
    last_block_ns INTEGER,
    updated_ns    INTEGER NOT NULL
);

-- Alarms: one row per episode of a rule in a bin; alarm_events is its history.
CREATE TABLE alarms (
    id          INTEGER PRIMARY KEY,
    rule        TEXT NOT NULL,
    bin         INTEGER,
    state       TEXT NOT NULL CHECK (state IN ('firing', 'resolved', 'acknowledged')),
    value       REAL,
    threshold   REAL,
    labels      TEXT NOT NULL,                      -- JSON object
    annotations TEXT NOT NULL,                      -- JSON object
    started_ns  INTEGER NOT NULL,
    updated_ns  INTEGER NOT NULL,
    resolved_ns INTEGER,
    acked_ns    INTEGER,
    acked_by    TEXT
);
CREATE INDEX alarms_open ON alarms (rule, bin) WHERE resolved_ns IS NULL;

CREATE TABLE alarm_events (
    id       INTEGER PRIMARY KEY,
    alarm_id INTEGER NOT NULL REFERENCES alarms (id) ON DELETE CASCADE,
    state    TEXT NOT NULL,
    at_ns    INTEGER NOT NULL,
    value    REAL,
    by       TEXT
);
CREATE INDEX alarm_events_alarm ON alarm_events (alarm_id, id);

-- Durable webhook outbox: one row per (notification, receiver), delivered oldest first.
CREATE TABLE webhook_outbox (
    id              INTEGER PRIMARY KEY AUTOINCREMENT,
    receiver        TEXT NOT NULL,
    alarm_id        INTEGER,
    fingerprint     TEXT NOT NULL,
    payload         TEXT NOT NULL,                  -- the exact JSON body sent
    created_ns      INTEGER NOT NULL,
    attempts        INTEGER NOT NULL DEFAULT 0,
    next_attempt_ns INTEGER NOT NULL,
    delivered_ns    INTEGER,
    last_error      TEXT,
    last_status     INTEGER
);
CREATE INDEX webhook_outbox_pending ON webhook_outbox (receiver, id) WHERE delivered_ns IS NULL;
