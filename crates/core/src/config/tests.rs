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

/// The default site's text with lane 2's FAD channels (15, 16) turned into monitor channels.
fn lane_2_without_fads(fad: &str) -> String {
    default_text()
        .replacen("role = \"fad\"\nlane = 2", "role = \"monitor\"", 2)
        .replacen(
            "y = \"5.75 m\"\ndirection = \"increasing\"",
            &format!("y = \"5.75 m\"\ndirection = \"increasing\"\nfad = {fad}"),
            1,
        )
}

#[test]
fn a_one_lane_site_without_simulator_or_wim_sections_loads() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/one-lane.toml");
    let c = Config::load(path).unwrap();
    assert_eq!(c.site.lanes.len(), 1);
    assert_eq!(c.site.lanes[0].weighing_channels, vec![1, 2, 3, 4, 5, 6]);
    assert_eq!(c.site.lanes[0].fad_channels, [7, 8]);
    // The simulator's default lane split follows the lane count; the default acceleration
    // source keeps lane 1's gauge 6 and drops lane 2's (no such lane).
    assert_eq!(c.simulator.traffic.lane_shares, vec![1.0]);
    assert_eq!(c.site.wim.accel_sources.len(), 1);
    assert_eq!(c.site.wim.accel_sources[0].channel, 6);
    // The default site keeps the Šentvid split and both sources.
    let d = Config::default_config();
    assert_eq!(d.simulator.traffic.lane_shares, vec![0.8, 0.2]);
    assert_eq!(d.site.wim.accel_sources.len(), 2);
    // Written shares must still fit the lane count.
    let bad = std::fs::read_to_string(path).unwrap()
        + "\n[simulator.traffic]\nlane_shares = [0.5, 0.5]\n";
    let p = problems(&bad);
    assert!(
        p.iter().any(|m| m.contains("one share per lane (1)")),
        "{p:?}"
    );
}

#[test]
fn the_four_lane_site_orders_each_fad_pair_in_its_own_direction() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/four-lane.toml");
    let c = Config::load(path).unwrap();
    let s = &c.site;
    assert_eq!(s.lanes.len(), 4);
    assert_eq!(c.simulator.traffic.lane_shares, vec![0.25; 4]);
    for l in &s.lanes {
        let [a, b] = l.fad_channels.map(|id| s.channel(id).unwrap().x_m);
        match l.direction {
            TravelDirection::Increasing => assert_eq!((a, b), (1.5, 4.5)),
            TravelDirection::Decreasing => assert_eq!((a, b), (4.5, 1.5)),
        }
        assert_eq!(l.weighing_channels.len(), 4);
    }
    // The Šentvid acceleration sources name channels that are not these lanes' gauges.
    assert!(s.wim.accel_sources.is_empty());
}

#[test]
fn a_lane_may_borrow_a_neighbours_fads_or_use_its_weighing_gauges() {
    let c = Config::from_toml(&lane_2_without_fads("1"), "t.toml").unwrap();
    assert_eq!(c.site.lanes[1].fad_channels, [7, 8]);
    assert_eq!(c.site.lanes[1].fad_source, FadSource::Lane(1));
    // Without FADs, the lane's gauges must be at two positions along the bridge.
    let p = problems(&lane_2_without_fads("\"none\""));
    assert!(
        p.iter()
            .any(|m| m.contains("lane[1] (id 2).fad") && m.contains("two positions")),
        "{p:?}"
    );
    let moved = lane_2_without_fads("\"none\"").replacen(
        "x = \"3.0 m\"\ny = \"4.25 m\"",
        "x = \"1.5 m\"\ny = \"4.25 m\"",
        1,
    );
    let c = Config::from_toml(&moved, "t.toml").unwrap();
    assert_eq!(c.site.lanes[1].fad_channels, [9, 14]);
    assert_eq!(c.site.lanes[1].fad_source, FadSource::WeighingGauges);
    // Conflicts and typos are named.
    let both = default_text().replacen(
        "y = \"5.75 m\"\ndirection = \"increasing\"",
        "y = \"5.75 m\"\ndirection = \"increasing\"\nfad = 1",
        1,
    );
    let p = problems(&both);
    assert!(
        p.iter()
            .any(|m| m.contains("fad = 1 conflicts with the lane's own FAD channels [15, 16]")),
        "{p:?}"
    );
    let p = problems(&lane_2_without_fads("\"nope\""));
    assert!(p.iter().any(|m| m.contains("'nope'")), "{p:?}");
    let p = problems(&lane_2_without_fads("3"));
    assert!(p.iter().any(|m| m.contains("unknown lane 3")), "{p:?}");
    // Still no FAD and no `fad` key: the message says what may be done.
    let p = problems(&default_text().replacen("role = \"fad\"\nlane = 2", "role = \"monitor\"", 2));
    assert!(
        p.iter()
            .any(|m| m.contains("found 0") && m.contains("fad = <lane>")),
        "{p:?}"
    );
}

#[test]
fn a_weighing_channel_may_serve_several_lanes_a_fad_only_one() {
    let t = default_text().replacen(
        "role = \"weighing\"\nlane = 2",
        "role = \"weighing\"\nlanes = [1, 2]",
        1,
    );
    let c = Config::from_toml(&t, "t.toml").unwrap();
    assert_eq!(c.site.lanes[0].weighing_channels, vec![1, 2, 3, 4, 5, 6, 9]);
    assert_eq!(
        c.site.lanes[1].weighing_channels,
        vec![9, 10, 11, 12, 13, 14]
    );
    assert_eq!(c.site.channel(9).unwrap().lanes, vec![1, 2]);
    let json = serde_json::to_string(&c.published_site()).unwrap();
    assert!(json.contains("\"lanes\":[1,2]"), "{json}");
    // `lane` and `lanes` together, a FAD in two lanes, an unknown lane in the list.
    let t = default_text().replacen(
        "role = \"weighing\"\nlane = 2",
        "role = \"weighing\"\nlane = 2\nlanes = [2]",
        1,
    );
    assert!(
        problems(&t)
            .iter()
            .any(|m| m.contains("id 9).lanes") && m.contains("both given"))
    );
    let t = default_text().replacen(
        "role = \"fad\"\nlane = 2",
        "role = \"fad\"\nlanes = [1, 2]",
        1,
    );
    assert!(
        problems(&t)
            .iter()
            .any(|m| m.contains("id 15).lanes") && m.contains("only a weighing channel"))
    );
    let t = default_text().replacen(
        "role = \"weighing\"\nlane = 2",
        "role = \"weighing\"\nlanes = [2, 5]",
        1,
    );
    assert!(
        problems(&t)
            .iter()
            .any(|m| m.contains("id 9).lanes: unknown lane 5"))
    );
}

#[test]
fn every_site_file_in_config_loads() {
    // Backward compatibility: the bundled site files load as they are (the campaign example is
    // a campaign, not a site).
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config");
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let path = e.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if name.ends_with(".toml") && !name.starts_with("campaign") {
            Config::load(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
            n += 1;
        }
    }
    assert!(n >= 5, "{n}");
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
