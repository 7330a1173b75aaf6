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
        &format!("{what} id"),
        json!({"type": "integer"}),
    )
}

fn from_to() -> Vec<Value> {
    let t = json!({"oneOf": [{"type": "integer"}, {"type": "string", "format": "date-time"}]});
    vec![
        param(
            "from",
            "query",
            "Inclusive start: ns since the Unix epoch or RFC 3339 (alias from_ns)",
            t.clone(),
        ),
        param(
            "to",
            "query",
            "Exclusive end: ns since the Unix epoch or RFC 3339 (alias to_ns)",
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

/// A GET operation with the standard 400 (parameters) answer when it has parameters.
fn get(summary: &str, params: Vec<Value>, extra: &[(&str, Value)]) -> Value {
    let mut responses = json!({ "200": ok("OK", object()) });
    if !params.is_empty() {
        responses["400"] = error("A parameter is malformed or out of range");
    }
    for (k, v) in extra {
        responses[*k] = v.clone();
    }
    json!({ "summary": summary, "parameters": params, "responses": responses })
}

/// A state-changing operation (bearer token).
fn changing(
    summary: &str,
    params: Vec<Value>,
    body: Option<Value>,
    extra: &[(&str, Value)],
) -> Value {
    let mut responses = json!({
        "200": ok("Done", object()),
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
            param("lane", "query", "Lane number", json!({"type": "integer"})),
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
                "next_cursor of the previous page (same filters and order)",
                json!({"type": "string"}),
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
            "/api/v1/health": { "get": get("Liveness: 200 while the process serves", vec![], &[]) },
            "/api/v1/ready": { "get": get("Readiness: 200 when the store is open and the source delivers", vec![],
                &[("503", error("Not ready"))]) },
            "/api/v1/site": { "get": get("The validated site (bridge, lanes, channels), SI units", vec![], &[]) },
            "/api/v1/status": { "get": get("Ingest status, open alarm count, last vehicle", vec![], &[]) },
            "/api/v1/vehicles": { "get": vehicles },
            "/api/v1/vehicles/counts": { "get": get("Vehicles per UTC day", from_to(), &[]) },
            "/api/v1/vehicles/histogram": { "get": get("Gross-weight histogram of the vehicles in a range, kN (dashboard)",
                { let mut p = from_to(); p.extend([
                    param("lane", "query", "Lane number", json!({"type": "integer"})),
                    param("class", "query", "Axle-group class code", json!({"type": "string"})),
                    param("width_kn", "query", "Bar width, kN (default 20)", json!({"type": "number", "minimum": 1, "maximum": 1000})),
                    param("weight", "query", "strain (default) or acceleration B-WIM gross weight", json!({"enum": ["strain", "acceleration"]}))]); p },
                &[]) },
            "/api/v1/vehicles/frequencies": { "get": get("First natural frequency (Hz) against deck temperature (°C) per vehicle, its line fit and the monitor's first_frequency bins (dashboard)",
                range_limit(2_000, 20_000), &[]) },
            "/api/v1/vehicles/{id}": { "get": get("One vehicle with its event signals", vec![id_param("Vehicle")],
                &[("404", not_found("vehicle"))]) },
            "/api/v1/vehicles/{id}/analysis": { "get": get("CWT ridge, IMFs and damage-location estimate of the vehicle's event (docs/analysis.md)",
                vec![id_param("Vehicle")],
                &[("404", not_found("vehicle or its event signals")), ("422", error("The event cannot be analysed (no acceleration source, too short)"))]) },
            "/api/v1/rejected": { "get": get("Rejected events and counts per reason", range_limit(100, 10_000), &[]) },
            "/api/v1/indicators": { "get": get("The current indicator snapshot", vec![],
                &[("404", error("No snapshot yet"))]) },
            "/api/v1/indicators/history": { "get": get("Stored indicator snapshots in a time range", range_limit(100, 10_000), &[]) },
            "/api/v1/indicators/series": { "get": get("Per temperature bin: rolling mean and std against the baseline over the stored snapshots (dashboard)",
                { let mut p = vec![param("statistic", "query", "Statistic (default: the first tracked)",
                    json!({"enum": ["acceleration_steer_axle", "acceleration_gvw", "strain_gvw", "first_frequency"]}))];
                  p.extend(range_limit(2_000, 10_000)); p },
                &[]) },
            "/api/v1/bins": { "get": get("Temperature bins and their current-window indicators", vec![],
                &[("404", error("No snapshot yet"))]) },
            "/api/v1/baselines": { "get": get("The baselines per statistic and bin", vec![],
                &[("404", error("No snapshot yet"))]) },
            "/api/v1/alarms": { "get": get("Alarms, newest first",
                vec![param("state", "query", "open (default), past or all", json!({"enum": ["open", "past", "all"]})), limit(100, 10_000)], &[]) },
            "/api/v1/alarms/{id}": { "get": get("One alarm with its history and webhook delivery status",
                vec![id_param("Alarm")], &[("404", not_found("alarm"))]) },
            "/api/v1/alarms/{id}/ack": { "post": changing("Acknowledge an open alarm", vec![id_param("Alarm")],
                Some(json!({"required": false, "content": {"application/json": {"schema": {
                    "type": "object", "properties": {"by": {"type": "string", "maxLength": 100}},
                    "additionalProperties": false}}}})),
                &[("404", not_found("alarm")), ("409", error("The alarm is resolved")),
                  ("422", error("Invalid `by`"))]) },
            "/api/v1/calibration": { "get": get("The active calibration", vec![],
                &[("404", error("No calibration is active"))]) },
            "/api/v1/calibrations": {
                "get": get("Every calibration version, newest first, without data", vec![], &[]),
                "post": changing("Upload a calibration file (as `bridgewatch calibrate` writes it)",
                    vec![param("activate", "query", "Activate it at once", json!({"type": "boolean"})),
                         param("label", "query", "Label (default: site, method, creation time)", json!({"type": "string"}))],
                    Some(json!({"required": true, "content": {"application/json": {"schema": object()}}})),
                    &[("201", ok("Stored", object())), ("422", error("Not a calibration for this site"))]),
            },
            "/api/v1/calibrations/{id}": { "get": get("One calibration version with its data",
                vec![id_param("Calibration")], &[("404", not_found("calibration"))]) },
            "/api/v1/calibrations/{id}/activate": { "post": changing("Make a stored calibration the active one",
                vec![id_param("Calibration")], None, &[("404", not_found("calibration"))]) },
            "/metrics": { "get": {
                "summary": "Prometheus metrics (OpenMetrics text)",
                "responses": { "200": { "description": "OK",
                    "content": { "application/openmetrics-text": { "schema": {"type": "string"} } } } } } },
            "/openapi.json": { "get": get("This document", vec![], &[]) },
        },
        "components": {
            "schemas": {
                "Error": {
                    "type": "object",
                    "required": ["error"],
                    "properties": { "error": {
                        "type": "object", "required": ["code", "message"],
                        "properties": { "code": {"type": "string"}, "message": {"type": "string"} } } }
                }
            },
            "securitySchemes": { "bearer": { "type": "http", "scheme": "bearer" } }
        }
    })
}
