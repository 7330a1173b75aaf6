//! Alertmanager webhook payloads (version "4"), built from a stored alarm so that firing and
//! resolved notifications of one alarm carry the same labels and fingerprint.

pub use crate::model::time::rfc3339;
use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::store::{AlarmRow, AlarmStatus};

/// Alertmanager's `endsAt` for an alert that has not ended.
pub const ZERO_TIME: &str = "0001-01-01T00:00:00Z";

/// The webhook body, field for field as Alertmanager sends it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct WebhookPayload {
    pub version: String,
    pub group_key: String,
    pub truncated_alerts: u64,
    pub status: String,
    pub receiver: String,
    pub group_labels: BTreeMap<String, String>,
    pub common_labels: BTreeMap<String, String>,
    pub common_annotations: BTreeMap<String, String>,
    #[serde(rename = "externalURL")]
    pub external_url: String,
    pub alerts: Vec<Alert>,
}

/// One alert inside a [`WebhookPayload`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct Alert {
    pub status: String,
    pub labels: BTreeMap<String, String>,
    pub annotations: BTreeMap<String, String>,
    pub starts_at: String,
    pub ends_at: String,
    #[serde(rename = "generatorURL")]
    pub generator_url: String,
    pub fingerprint: String,
}

/// Prometheus' label-set fingerprint: FNV-1a 64 over the labels sorted by name, each name and
/// value followed by the separator byte 0xff (`model.labelSetToFingerprint`).
pub fn fingerprint_u64(labels: &BTreeMap<String, String>) -> u64 {
    const OFFSET: u64 = 14_695_981_039_346_656_037;
    const PRIME: u64 = 1_099_511_628_211;
    let mut h = OFFSET;
    let mut add = |bytes: &[u8]| {
        for b in bytes {
            h ^= u64::from(*b);
            h = h.wrapping_mul(PRIME);
        }
    };
    for (k, v) in labels {
        add(k.as_bytes());
        add(&[0xff]);
        add(v.as_bytes());
        add(&[0xff]);
    }
    h
}

/// The fingerprint as Alertmanager prints it: 16 lower-case hex digits.
pub fn fingerprint(labels: &BTreeMap<String, String>) -> String {
    format!("{:016x}", fingerprint_u64(labels))
}

/// The labels of an alarm's alert: its stored labels plus `alertname` (the rule) and `bin`.
pub fn alarm_labels(alarm: &AlarmRow) -> BTreeMap<String, String> {
    let mut labels = alarm.labels.clone();
    labels.insert("alertname".into(), alarm.rule.clone());
    if let Some(bin) = alarm.bin {
        labels.insert("bin".into(), bin.to_string());
    }
    labels
}

fn fmt_num(v: Option<f64>) -> String {
    v.map_or_else(|| "NaN".to_string(), |x| format!("{x}"))
}

/// Builds the payload for `receiver` from the alarm's current state.
pub fn build_payload(alarm: &AlarmRow, receiver: &str, external_url: &str) -> WebhookPayload {
    let labels = alarm_labels(alarm);
    let mut annotations = alarm.annotations.clone();
    annotations.insert("value".into(), fmt_num(alarm.value));
    annotations.insert("threshold".into(), fmt_num(alarm.threshold));
    let status = if alarm.state == AlarmStatus::Resolved {
        "resolved"
    } else {
        "firing"
    };
    let mut group_labels = BTreeMap::new();
    group_labels.insert("alertname".to_string(), alarm.rule.clone());
    if let Some(bin) = alarm.bin {
        group_labels.insert("bin".to_string(), bin.to_string());
    }
    let group_key = format!(
        "{{}}:{{{}}}",
        group_labels
            .iter()
            .map(|(k, v)| format!("{k}={v:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let base = external_url.trim_end_matches('/');
    let alert = Alert {
        status: status.to_string(),
        labels: labels.clone(),
        annotations: annotations.clone(),
        starts_at: rfc3339(alarm.started_ns),
        ends_at: alarm
            .resolved_ns
            .map_or_else(|| ZERO_TIME.to_string(), rfc3339),
        generator_url: format!("{base}/api/v1/alarms/{}", alarm.id),
        fingerprint: fingerprint(&labels),
    };
    WebhookPayload {
        version: "4".to_string(),
        group_key,
        truncated_alerts: 0,
        status: status.to_string(),
        receiver: receiver.to_string(),
        group_labels,
        common_labels: labels,
        common_annotations: annotations,
        external_url: base.to_string(),
        alerts: vec![alert],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprint_matches_prometheus_reference() {
        // prometheus/common model/fingerprinting_test.go, TestMetricToFingerprint:
        // {} → 14695981039346656037 and
        // {"name": "garland, briggs", "fear": "love is not enough"} → 5799056148416392346.
        assert_eq!(
            fingerprint_u64(&BTreeMap::new()),
            14_695_981_039_346_656_037
        );
        let mut l = BTreeMap::new();
        l.insert("name".to_string(), "garland, briggs".to_string());
        l.insert("fear".to_string(), "love is not enough".to_string());
        assert_eq!(fingerprint_u64(&l), 5_799_056_148_416_392_346);
        assert_eq!(
            fingerprint(&l),
            format!("{:016x}", 5_799_056_148_416_392_346u64)
        );
        assert_eq!(fingerprint(&l).len(), 16);
    }

    #[test]
    fn rfc3339_matches_known_instants() {
        // 1_700_000_000 s is 2023-11-14T22:13:20Z (the widely quoted epoch milestone).
        assert_eq!(
            rfc3339(1_700_000_000 * 1_000_000_000 + 5_000_000),
            "2023-11-14T22:13:20.005Z"
        );
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00.000Z");
        // 951_782_400 s = 2000-02-29T00:00:00Z (leap day of a year divisible by 400).
        assert_eq!(
            rfc3339(951_782_400 * 1_000_000_000),
            "2000-02-29T00:00:00.000Z"
        );
        // One ms before the epoch.
        assert_eq!(rfc3339(-1_000_000), "1969-12-31T23:59:59.999Z");
    }

    #[test]
    fn rfc3339_agrees_with_httpdate_over_many_days() {
        // Independent reference: httpdate's IMF-fixdate formatter, compared field by field.
        for k in 0..2_000i64 {
            let secs = k * 86_400 * 7 + k * 3_677;
            let t = std::time::UNIX_EPOCH + std::time::Duration::from_secs(secs as u64);
            let http = httpdate::fmt_http_date(t); // "Sun, 06 Nov 1994 08:49:37 GMT"
            let ours = rfc3339(secs * 1_000_000_000);
            let parts: Vec<&str> = http.split(' ').collect();
            let months = [
                "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
            ];
            let m = months.iter().position(|x| *x == parts[2]).unwrap() + 1;
            let expect = format!("{}-{:02}-{}T{}.000Z", parts[3], m, parts[1], parts[4]);
            assert_eq!(ours, expect);
        }
    }
}
