use super::*;

fn default_text() -> String {
    DEFAULT_SITE_TOML.to_string()
}

fn problems(text: &str) -> Vec<String> {
    match Config::from_toml(text, "test.toml") {
        Err(ConfigError::Invalid { problems, .. }) => problems,
        Err(e) => panic!("expected validation problems, got {e}"),
        Ok(_) => panic!("expected validation problems, got a valid site"),
    }
}

#[test]
fn default_site_is_the_sentvid_layout() {
    let s = Site::default_site();
    assert_eq!(s.sample_rate_hz, 512);
    assert_eq!(s.block_samples, 512);
    assert_eq!(s.bridge.spans_m, vec![6.0]);
    assert_eq!(s.bridge.youngs_modulus_pa, 35e9);
    assert_eq!(s.channels.len(), 16);
    assert_eq!(s.lanes.len(), 2);
    assert_eq!(s.lanes[0].weighing_channels, vec![1, 2, 3, 4, 5, 6]);
    assert_eq!(s.lanes[0].fad_channels, [7, 8]);
    assert_eq!(s.lanes[1].weighing_channels, vec![9, 10, 11, 12, 13, 14]);
    assert_eq!(s.lanes[1].fad_channels, [15, 16]);
    assert_eq!(s.channel(1).unwrap().scale_to_si, 1e-6);
    assert!((s.bridge.modulus_temperature_coefficient_per_c + 0.0017).abs() < 1e-12);
    assert_eq!(s.temperature.max_age_s, 120.0);
}

#[test]
fn modulus_follows_temperature() {
    let s = Site::default_site();
    let e30 = s.bridge.modulus_at(30.0);
    assert!((e30 / 35e9 - (1.0 - 0.017)).abs() < 1e-12);
}

#[test]
fn sensor_off_the_bridge_is_named() {
    let t = default_text().replacen("x = \"3.0 m\"", "x = \"7.5 m\"", 1);
    let p = problems(&t);
    assert!(
        p.iter()
            .any(|m| m.contains("id 1") && m.contains("sensor off the bridge")),
        "{p:?}"
    );
}

#[test]
fn bad_units_are_named() {
    let t = default_text().replacen("units = \"microstrain\"", "units = \"volts\"", 1);
    let p = problems(&t);
    assert!(
        p.iter()
            .any(|m| m.contains("id 1") && m.contains("bad units") && m.contains("volts")),
        "{p:?}"
    );
    let t = default_text().replace("youngs_modulus = \"35 GPa\"", "youngs_modulus = \"35 m\"");
    let p = problems(&t);
    assert!(
        p.iter()
            .any(|m| m.contains("bridge.youngs_modulus") && m.contains("'m'")),
        "{p:?}"
    );
}

#[test]
fn unknown_lane_and_missing_fad_are_named() {
    let t = default_text().replacen("lane = 1\nx = \"1.5 m\"", "lane = 3\nx = \"1.5 m\"", 1);
    let p = problems(&t);
    assert!(p.iter().any(|m| m.contains("unknown lane 3")), "{p:?}");
    assert!(
        p.iter()
            .any(|m| m.contains("exactly two FAD channels, found 1")),
        "{p:?}"
    );
}

#[test]
fn non_power_of_two_rate_is_rejected() {
    let t = default_text().replace("sample_rate_hz = 512", "sample_rate_hz = 500");
    let p = problems(&t);
    assert!(p.iter().any(|m| m.contains("power of two")), "{p:?}");
}

#[test]
fn unknown_field_is_a_parse_error_naming_it() {
    let t = default_text().replace("[bridge]\n", "[bridge]\nyoungs_modulos = 1\n");
    match Config::from_toml(&t, "x.toml") {
        Err(ConfigError::Parse { message, .. }) => {
            assert!(message.contains("youngs_modulos"), "{message}")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn all_problems_are_reported_at_once() {
    let t = default_text()
        .replace("sample_rate_hz = 512", "sample_rate_hz = 500")
        .replace("damping_ratio = 0.03", "damping_ratio = 0.9");
    assert!(problems(&t).len() >= 2);
}

#[test]
fn daemon_and_alert_sections_validate_and_stay_out_of_the_serialised_site() {
    let t = format!(
        "{}\n[daemon]\nspeed = 10\nlisten = \"127.0.0.1:9999\"\n\n[[alert.receivers]]\nname = \"ops\"\nurl = \"https://example.org/hook\"\nsecret = \"s3cret\"\n",
        default_text()
    );
    let config = Config::from_toml(&t, "x.toml").unwrap();
    assert_eq!(config.daemon.speed, 10.0);
    assert_eq!(config.daemon.listen, "127.0.0.1:9999");
    assert_eq!(config.alert.receivers[0].secret.as_deref(), Some("s3cret"));
    // The published site goes into every recording and the API: never the webhook secret.
    let json = serde_json::to_string(&config.published_site()).unwrap();
    assert!(
        !json.contains("s3cret") && !json.contains("\"daemon\""),
        "{json}"
    );

    let bad = format!(
        "{}\n[daemon]\nspeed = -1\nsource = \"replay\"\nlisten = \"nowhere\"\n\n[[alert.receivers]]\nname = \"a\"\nurl = \"ftp://x\"\n\n[[alert.receivers]]\nname = \"a\"\nurl = \"http://x\"\n",
        default_text()
    );
    let p = problems(&bad);
    for needle in [
        "daemon.speed",
        "daemon.replay_path is required",
        "daemon.listen",
        "must start with http",
        "used twice",
    ] {
        assert!(p.iter().any(|m| m.contains(needle)), "{needle}: {p:?}");
    }
}

#[test]
fn the_deploy_example_site_file_validates() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../deploy/site.example.toml"
    );
    let config = Config::load(path).unwrap();
    assert_eq!(config.daemon.source.kind(), daemon::SourceKind::Tcp);
    assert_eq!(config.alert.receivers.len(), 1);
}

#[test]
fn the_published_site_keeps_its_fields_in_order() {
    // Recordings and `/site` carry this object; its keys and their order are part of the format
    // (docs/mcap.md, docs/api.md).
    let config = Config::default_config();
    let json = serde_json::to_string(&config.published_site()).unwrap();
    let keys = [
        "name",
        "sample_rate_hz",
        "block_samples",
        "bridge",
        "lanes",
        "channels",
        "temperature",
        "simulator",
        "wim",
        "monitor",
    ];
    let at: Vec<usize> = keys
        .iter()
        .map(|k| {
            json.find(&format!("\"{k}\":"))
                .unwrap_or_else(|| panic!("{k} missing: {json}"))
        })
        .collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "{at:?} {json}");
    let value: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(value.as_object().unwrap().len(), keys.len(), "{json}");
}

#[test]
fn monitor_selfcal_keys_parse_and_bad_ones_are_named() {
    let c = Config::from_toml(&default_text(), "x.toml").unwrap();
    assert_eq!(c.monitor.selfcal, monitor::SelfCalConfig::default());
    assert!(c.monitor.selfcal.enabled);
    let t = format!(
        "{}\n[monitor.selfcal]\nenabled = false\nwindow = 80\nmax_correction = 0.03\n",
        default_text()
    );
    let s = Config::from_toml(&t, "x.toml").unwrap().monitor.selfcal;
    assert_eq!((s.enabled, s.window, s.max_correction), (false, 80, 0.03));
    let t = format!(
        "{}\n[monitor.selfcal]\nwindow = 0\nmax_correction = 1.5\n",
        default_text()
    );
    let p = problems(&t);
    assert!(p.iter().any(|m| m.contains("selfcal.window")), "{p:?}");
    assert!(
        p.iter()
            .any(|m| m.contains("selfcal.max_correction") && m.contains("1.5")),
        "{p:?}"
    );
}
