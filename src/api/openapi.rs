//! The OpenAPI 3.1 document served at `/openapi.json`, written by hand.
//!
//! A hand-written document keeps the build free of a derive framework; `tests/api_routes.rs`
//! checks it against the router (every route served is documented, every documented route is
//! served), so it cannot silently drift.

use serde_json::{Value, json};

fn param(name: &str, location: &str, description: &str, schema: Value) -> Value {
    json!({ "name": name, "in": location, "description": description, "schema": schema,
            "required": location == "path" })
}

fn id_param(what: &str) -> Value {
    param(
        "id",
        "path",
        &format!("{what} id (1 ..= 2^63 − 1; a larger or non-numeric id is 400)"),
        json!({"type": "integer", "format": "int64", "minimum": 1, "maximum": i64::MAX}),
    )
}

fn from_to() -> Vec<Value> {
    let t = json!({"oneOf": [{"type": "integer", "format": "int64"},
                             {"type": "string", "format": "date-time"}]});
    vec![
        param(
            "from",
            "query",
            "Inclusive start: ns since the Unix epoch (int64) or RFC 3339 (alias from_ns); must be \
             before `to` (from == to is 400 bad_time_range)",
            t.clone(),
        ),
        param(
            "to",
            "query",
            "Exclusive end: ns since the Unix epoch (int64) or RFC 3339 (alias to_ns); must be \
             after `from`",
            t,
        ),
    ]
}

fn limit(default: u32, max: u32) -> Value {
    param(
        "limit",
        "query",
        &format!("Maximum number of items (default {default})"),
        json!({"type": "integer", "minimum": 1, "maximum": max}),
    )
}

fn ok(description: &str, schema: Value) -> Value {
    json!({ "description": description, "content": { "application/json": { "schema": schema } } })
}

fn error(description: &str) -> Value {
    ok(description, json!({"$ref": "#/components/schemas/Error"}))
}

fn object() -> Value {
    json!({"type": "object"})
}

/// A reference to a component schema.
fn r(name: &str) -> Value {
    json!({ "$ref": format!("#/components/schemas/{name}") })
}

/// An object whose every listed property is required (more may appear).
fn obj(props: Value) -> Value {
    let required: Vec<String> = props
        .as_object()
        .map(|m| m.keys().cloned().collect())
        .unwrap_or_default();
    json!({ "type": "object", "required": required, "properties": props })
}

fn arr(items: Value) -> Value {
    json!({ "type": "array", "items": items })
}

/// `T` or `null` (for a JSON-schema type name).
fn or_null(t: &str) -> Value {
    json!({ "type": [t, "null"] })
}

/// A schema or `null`.
fn nullable(schema: Value) -> Value {
    json!({ "oneOf": [schema, {"type": "null"}] })
}

/// A GET operation answering `schema`, with the standard 400 (parameters) answer when it has
/// parameters.
fn get(summary: &str, params: Vec<Value>, schema: Value, extra: &[(&str, Value)]) -> Value {
    let mut responses = json!({ "200": ok("OK", schema) });
    if !params.is_empty() {
        responses["400"] = error("A parameter is malformed or out of range");
    }
    for (k, v) in extra {
        responses[*k] = v.clone();
    }
    json!({ "summary": summary, "parameters": params, "responses": responses })
}

/// A state-changing operation (bearer token) answering `schema`.
fn changing(
    summary: &str,
    params: Vec<Value>,
    body: Option<Value>,
    schema: Value,
    extra: &[(&str, Value)],
) -> Value {
    let mut responses = json!({
        "200": ok("Done", schema),
        "400": error("Malformed parameters or body"),
        "401": error("No or wrong bearer token"),
        "403": error("No API token is configured: state-changing requests are disabled"),
        "413": error("Body larger than the configured limit"),
        "503": error("The daemon did not answer in time"),
    });
    for (k, v) in extra {
        responses[*k] = v.clone();
    }
    let mut op = json!({ "summary": summary, "parameters": params, "responses": responses,
                         "security": [{"bearer": []}] });
    if let Some(b) = body {
        op["requestBody"] = b;
    }
    op
}

/// The document; `server` is the API's external base URL.
pub fn document(server: &str) -> Value {
    let not_found = |what: &str| error(&format!("No such {what}"));
    let vehicle_params = {
        let mut p = from_to();
        p.extend([
            param(
                "lane",
                "query",
                "Lane number",
                json!({"type": "integer", "minimum": 0, "maximum": 255}),
            ),
            param(
                "class",
                "query",
                "Axle-group class code (e.g. 113)",
                json!({"type": "string"}),
            ),
            param(
                "min_gvw_kn",
                "query",
                "Minimum strain B-WIM gross weight, kN",
                json!({"type": "number"}),
            ),
            param(
                "max_gvw_kn",
                "query",
                "Maximum strain B-WIM gross weight, kN",
                json!({"type": "number"}),
            ),
            param(
                "cursor",
                "query",
                "next_cursor of the previous page (same filters and order); an empty or \
                 malformed cursor is 400 bad_cursor",
                json!({"type": "string", "minLength": 1, "pattern": "^-?[0-9]+:[0-9]+$"}),
            ),
            limit(100, 1000),
            param(
                "order",
                "query",
                "desc (newest first, default) or asc",
                json!({"enum": ["asc", "desc"]}),
            ),
            param(
                "format",
                "query",
                "json (default) or csv; Accept: text/csv also selects CSV",
                json!({"enum": ["json", "csv"]}),
            ),
        ]);
        p
    };
    let range_limit = |d, m| {
        let mut p = from_to();
        p.push(limit(d, m));
        p
    };
    let mut vehicles = get(
        "Vehicles, filtered and cursor-paged (JSON or CSV)",
        vehicle_params,
        obj(json!({"items": arr(r("Vehicle")), "next_cursor": or_null("string")})),
        &[],
    );
    vehicles["responses"]["200"]["content"]["text/csv"] = json!({"schema": {"type": "string"}});
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "bridgewatch API",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "Bridge weigh-in-motion records, damage indicators, alarms and calibrations. \
                Times are ns since the Unix epoch, quantities SI unless a name says otherwise. \
                Every error is {\"error\": {\"code\", \"message\"}}."
        },
        "servers": [{ "url": server }],
        "paths": {
            "/api/v1/health": { "get": get("Liveness: 200 while the process serves", vec![],
                obj(json!({"status": {"const": "ok"}, "version": {"type": "string"}})), &[]) },
            "/api/v1/ready": { "get": get("Readiness: 200 while the source delivers blocks (the last one at most \
                `[daemon] stale_after_s` ago); 503 not_ready otherwise", vec![],
                obj(json!({"ready": {"const": true}, "source": {"type": "string"}, "message": or_null("string")})),
                &[("503", error("Not ready: not started, the source ended, or no block for stale_after_s"))]) },
            "/api/v1/site": { "get": get("The validated site (bridge, lanes, channels), SI units", vec![],
                obj(json!({"name": {"type": "string"}, "lanes": {"type": "array"}, "channels": {"type": "array"}})), &[]) },
            "/api/v1/status": { "get": get("Ingest status, open alarm count, last vehicle", vec![], r("Status"), &[]) },
            "/api/v1/vehicles": { "get": vehicles },
            "/api/v1/vehicles/counts": { "get": get("Vehicles per UTC day", from_to(),
                obj(json!({"days": arr(obj(json!({"day": {"type": "string", "format": "date"}, "count": {"type": "integer", "minimum": 0}}))),
                           "total": {"type": "integer", "minimum": 0}})), &[]) },
            "/api/v1/vehicles/histogram": { "get": get("Gross-weight histogram of the vehicles in a range, kN (dashboard)",
                { let mut p = from_to(); p.extend([
                    param("lane", "query", "Lane number", json!({"type": "integer", "minimum": 0, "maximum": 255})),
                    param("class", "query", "Axle-group class code", json!({"type": "string"})),
                    param("width_kn", "query", "Bar width, kN (default 20)", json!({"type": "number", "minimum": 1, "maximum": 1000})),
                    param("weight", "query", "strain (default) or acceleration B-WIM gross weight", json!({"enum": ["strain", "acceleration"]}))]); p },
                obj(json!({"weight": {"enum": ["strain", "acceleration"]}, "width_kn": {"type": "number"},
                           "edges_kn": arr(json!({"type": "number"})), "counts": arr(json!({"type": "integer", "minimum": 0})),
                           "vehicles": {"type": "integer", "minimum": 0}, "negative": {"type": "integer", "minimum": 0},
                           "truncated": {"type": "boolean"}})),
                &[]) },
            "/api/v1/vehicles/frequencies": { "get": get("First natural frequency (Hz) against deck temperature (°C) per vehicle, its line fit and the monitor's first_frequency bins (dashboard)",
                range_limit(2_000, 20_000),
                obj(json!({"time_ns": arr(json!({"type": "integer"})), "temperature_c": arr(json!({"type": "number"})),
                           "frequency_hz": arr(json!({"type": "number"})), "fit": nullable(r("LineFit")),
                           "bins": arr(obj(json!({"bin": {"type": "integer"}, "lower_c": {"type": "number"}, "upper_c": {"type": "number"},
                               "current_temperature_c": or_null("number"), "current_mean_hz": or_null("number"),
                               "baseline_temperature_c": or_null("number"), "baseline_mean_hz": or_null("number")})))})),
                &[]) },
            "/api/v1/vehicles/{id}": { "get": get("One vehicle with its event signals", vec![id_param("Vehicle")],
                obj(json!({"vehicle": r("Vehicle"), "signals": nullable(object())})),
                &[("404", not_found("vehicle"))]) },
            "/api/v1/vehicles/{id}/analysis": { "get": get("CWT ridge, IMFs and damage-location estimate of the vehicle's event (docs/analysis.md)",
                vec![id_param("Vehicle")], object(),
                &[("404", not_found("vehicle or its event signals")), ("422", error("The event cannot be analysed (no acceleration source, too short)"))]) },
            "/api/v1/rejected": { "get": get("Rejected events and counts per reason", range_limit(100, 10_000),
                obj(json!({"items": arr(obj(json!({"start_ns": {"type": "integer"}, "end_ns": {"type": "integer"},
                               "lane": or_null("integer"), "reason": {"type": "string"}, "detail": {"type": "string"}}))),
                           "counts": arr(obj(json!({"reason": {"type": "string"}, "count": {"type": "integer", "minimum": 0}})))})),
                &[]) },
            "/api/v1/indicators": { "get": get("The current indicator snapshot", vec![], r("Snapshot"),
                &[("404", error("No snapshot yet"))]) },
            "/api/v1/indicators/history": { "get": get("Stored indicator snapshots in a time range", range_limit(100, 10_000),
                obj(json!({"items": arr(obj(json!({"id": {"type": "integer"}, "time_ns": {"type": "integer"}, "data": r("Snapshot")})))})),
                &[]) },
            "/api/v1/indicators/series": { "get": get("Per temperature bin: rolling mean and std against the baseline over the stored snapshots (dashboard)",
                { let mut p = vec![param("statistic", "query", "Statistic (default: the first tracked)",
                    json!({"enum": ["acceleration_steer_axle", "acceleration_gvw", "strain_gvw", "first_frequency"]}))];
                  p.extend(range_limit(2_000, 10_000)); p },
                obj(json!({"statistic": or_null("string"), "unit": {"type": "string"}, "snapshots": {"type": "integer", "minimum": 0},
                           "bins": arr(obj(json!({"bin": {"type": "integer"}, "lower_c": {"type": "number"}, "upper_c": {"type": "number"},
                               "time_ns": arr(json!({"type": "integer"})), "current_mean": arr(or_null("number")),
                               "current_std": arr(or_null("number")), "current_n": arr(json!({"type": "integer", "minimum": 0})),
                               "baseline_mean": arr(or_null("number")), "baseline_std": arr(or_null("number")),
                               "baseline_frozen": arr(json!({"type": "boolean"}))})))})),
                &[]) },
            "/api/v1/bins": { "get": get("Temperature bins and their current-window indicators", vec![],
                obj(json!({"at_ns": or_null("integer"), "phase": r("Phase"), "edges_c": nullable(arr(json!({"type": "number"}))),
                           "bins": arr(r("BinBounds")),
                           "statistics": arr(obj(json!({"statistic": {"type": "string"}, "unit": {"type": "string"},
                               "bins": arr(r("BinIndicators")), "current_regression": nullable(object())})))})),
                &[("404", error("No snapshot yet"))]) },
            "/api/v1/baselines": { "get": get("The baselines per statistic and bin", vec![],
                obj(json!({"at_ns": or_null("integer"), "phase": r("Phase"), "all_frozen": {"type": "boolean"},
                           "statistics": arr(obj(json!({"statistic": {"type": "string"}, "unit": {"type": "string"},
                               "bins": arr(obj(json!({"bin": {"type": "integer"}, "lower_c": {"type": "number"}, "upper_c": {"type": "number"},
                                   "baseline": r("Summary"), "mean_temperature_c": or_null("number"), "frozen": {"type": "boolean"}}))),
                               "regression": nullable(object())})))})),
                &[("404", error("No snapshot yet"))]) },
            "/api/v1/alarms": { "get": get("Alarms, newest first",
                vec![param("state", "query", "open (default), past or all", json!({"enum": ["open", "past", "all"]})), limit(100, 10_000)],
                obj(json!({"items": arr(r("Alarm"))})), &[]) },
            "/api/v1/alarms/{id}": { "get": get("One alarm with its history and webhook delivery status",
                vec![id_param("Alarm")],
                obj(json!({"alarm": r("Alarm"),
                           "events": arr(obj(json!({"id": {"type": "integer"}, "alarm_id": {"type": "integer"}, "state": {"type": "string"},
                               "at_ns": {"type": "integer"}, "value": or_null("number"), "by": or_null("string")}))),
                           "deliveries": arr(obj(json!({"id": {"type": "integer"}, "receiver": {"type": "string"}, "created_ns": {"type": "integer"},
                               "attempts": {"type": "integer"}, "next_attempt_ns": {"type": "integer"}, "delivered_ns": or_null("integer"),
                               "last_error": or_null("string"), "last_status": or_null("integer")}))),
                           "receivers": arr(obj(json!({"receiver": {"type": "string"}, "delivered": {"type": "integer"}, "failed": {"type": "integer"},
                               "throttled": {"type": "integer"}, "breaker_opened": {"type": "integer"}, "breaker_state": {"type": "string"}})))})),
                &[("404", not_found("alarm"))]) },
            "/api/v1/alarms/{id}/ack": { "post": changing("Acknowledge an open alarm", vec![id_param("Alarm")],
                Some(json!({"required": false, "content": {"application/json": {"schema": {
                    "type": "object", "properties": {"by": {"type": "string", "minLength": 1, "maxLength": 100,
                        "description": "1–100 printable characters (empty or control characters: 422); default \"api\""}},
                    "additionalProperties": false}}}})),
                r("Alarm"),
                &[("404", not_found("alarm")), ("409", error("The alarm is resolved")),
                  ("422", error("Invalid `by` (empty, over 100 characters, or not printable)"))]) },
            "/api/v1/calibration": { "get": get("The active calibration", vec![], r("Calibration"),
                &[("404", error("No calibration is active"))]) },
            "/api/v1/calibration/selfcal": { "get": get("The steer-axle self-calibration of the reported weights, per lane",
                vec![], r("SelfCalibration"), &[]) },
            "/api/v1/calibrations": {
                "get": get("Every calibration version, newest first, without data", vec![],
                    obj(json!({"items": arr(r("Calibration"))})), &[]),
                "post": changing("Upload a calibration file (as `bridgewatch calibrate` writes it)",
                    vec![param("activate", "query", "Activate it at once", json!({"type": "boolean"})),
                         param("label", "query", "Label (default: site, method, creation time)", json!({"type": "string"}))],
                    Some(json!({"required": true, "content": {"application/json": {"schema": object()}}})),
                    obj(json!({"id": {"type": "integer"}, "active": {"type": "boolean"}, "label": {"type": "string"}, "metadata": object()})),
                    &[("201", ok("Stored", obj(json!({"id": {"type": "integer"}, "active": {"type": "boolean"},
                        "label": {"type": "string"}, "metadata": object()})))),
                      ("422", error("Not a calibration for this site"))]),
            },
            "/api/v1/calibrations/{id}": { "get": get("One calibration version with its data",
                vec![id_param("Calibration")], r("Calibration"), &[("404", not_found("calibration"))]) },
            "/api/v1/calibrations/{id}/activate": { "post": changing("Make a stored calibration the active one",
                vec![id_param("Calibration")], None,
                obj(json!({"id": {"type": "integer"}, "active": {"const": true}})),
                &[("404", not_found("calibration"))]) },
            "/metrics": { "get": {
                "summary": "Prometheus metrics (OpenMetrics text)",
                "responses": { "200": { "description": "OK",
                    "content": { "application/openmetrics-text": { "schema": {"type": "string"} } } } } } },
            "/openapi.json": { "get": get("This document", vec![],
                obj(json!({"openapi": {"type": "string"}, "paths": object(), "components": object()})), &[]) },
        },
        "components": {
            "schemas": components(),
            "securitySchemes": { "bearer": { "type": "http", "scheme": "bearer" } }
        }
    })
}

/// The response schemas shared by several operations.
fn components() -> Value {
    let int = json!({"type": "integer"});
    let num = json!({"type": "number"});
    // A NaN in a record (a χ² that could not be computed) is null in JSON.
    let weigh = obj(json!({
        "axle_loads_n": arr(or_null("number")), "gvw_n": or_null("number"),
        "reduced_chi2": or_null("number"), "condition_number": or_null("number"),
        "regularisation": or_null("number"),
    }));
    json!({
        "Error": {
            "type": "object",
            "required": ["error"],
            "properties": { "error": {
                "type": "object", "required": ["code", "message"],
                "properties": { "code": {"type": "string"}, "message": {"type": "string"} } } }
        },
        "Vehicle": obj(json!({
            "id": int, "time_ns": int, "lane": {"type": "integer", "minimum": 0, "maximum": 255},
            "speed_mps": or_null("number"), "spacings_m": arr(or_null("number")), "class": {"type": "string"},
            "temperature_c": or_null("number"), "strain": weigh.clone(), "acceleration": nullable(weigh),
            "free_vibration_hz": or_null("number"), "flags": {"type": "integer", "minimum": 0},
            "truth_id": or_null("integer"), "axle_count": {"type": "integer", "minimum": 0},
            "flag_names": arr(json!({"type": "string"})),
            "selfcal_factor": or_null("number"),
            "reported": obj(json!({"selfcal_factor": num, "gvw_n": or_null("number"),
                "axle_loads_n": arr(or_null("number"))})),
        })),
        "SelfCalibration": obj(json!({
            "enabled": {"type": "boolean"}, "window": {"type": "integer", "minimum": 0},
            "max_correction": num, "calibration_id": or_null("integer"),
            "lanes": arr(obj(json!({
                "lane": {"type": "integer", "minimum": 0, "maximum": 255}, "correction": num,
                "drift": or_null("number"), "drift_exceeded": {"type": "boolean"},
                "median_n": or_null("number"), "reference_n": or_null("number"),
                "trucks_in_window": {"type": "integer", "minimum": 0},
                "window": {"type": "integer", "minimum": 0},
                "trucks_since_reset": {"type": "integer", "minimum": 0},
            }))),
        })),
        "IngestStatus": obj(json!({
            "source": {"type": "string"}, "speed_factor": or_null("number"), "started_ns": int,
            "last_block_ns": or_null("integer"), "last_block_wall_ns": or_null("integer"),
            "last_vehicle_ns": or_null("integer"), "blocks": {"type": "integer", "minimum": 0},
            "vehicles": {"type": "integer", "minimum": 0}, "rejected": {"type": "integer", "minimum": 0},
            "dropped": {"type": "integer", "minimum": 0}, "ready": {"type": "boolean"},
            "message": or_null("string"), "seconds_since_last_block": or_null("number"),
            "stale_after_s": {"type": "number", "exclusiveMinimum": 0},
        })),
        "Status": obj(json!({
            "site": {"type": "string"}, "now_ns": int, "ingest": r("IngestStatus"),
            "open_alarms": {"type": "integer", "minimum": 0}, "stored_vehicles": {"type": "integer", "minimum": 0},
            "last_vehicle": nullable(r("Vehicle")),
        })),
        "Alarm": obj(json!({
            "id": int, "rule": {"type": "string"}, "bin": or_null("integer"),
            "state": {"enum": ["firing", "resolved", "acknowledged"]}, "value": or_null("number"),
            "threshold": or_null("number"), "labels": {"type": "object", "additionalProperties": {"type": "string"}},
            "annotations": {"type": "object", "additionalProperties": {"type": "string"}},
            "started_ns": int, "updated_ns": int, "resolved_ns": or_null("integer"),
            "acked_ns": or_null("integer"), "acked_by": or_null("string"),
        })),
        "Calibration": obj(json!({
            "id": int, "created_ns": int, "label": {"type": "string"}, "metadata": {},
            "data": {}, "active": {"type": "boolean"},
        })),
        "Phase": {"enum": ["learning_bins", "baseline", "monitoring"]},
        "Summary": obj(json!({"n": {"type": "integer", "minimum": 0}, "mean": or_null("number"), "std": or_null("number")})),
        "LineFit": obj(json!({"slope": num, "intercept": num, "r_squared": or_null("number"), "n": {"type": "integer", "minimum": 0}})),
        "BinBounds": obj(json!({"bin": {"type": "integer", "minimum": 0}, "lower_c": num, "upper_c": num})),
        "BinIndicators": obj(json!({
            "bin": {"type": "integer", "minimum": 0}, "lower_c": num, "upper_c": num,
            "current": r("Summary"), "baseline": r("Summary"), "baseline_frozen": {"type": "boolean"},
            "std_ratio": or_null("number"),
        })),
        "Snapshot": obj(json!({
            "at_ns": or_null("integer"), "phase": r("Phase"), "bin_edges_c": nullable(arr(num)),
            "held": {"type": "integer", "minimum": 0}, "counters": object(),
            "statistics": arr(obj(json!({"statistic": {"type": "string"}, "unit": {"type": "string"},
                "accepted": {"type": "integer", "minimum": 0}, "bins": arr(r("BinIndicators"))}))),
            "alarms": arr(object()),
        })),
    })
}
