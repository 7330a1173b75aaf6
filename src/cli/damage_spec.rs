//! Parse `--damage` specs of `simulate` (and `study`) into damage scenarios.
//!
//! Syntax: `KIND:LOSS@START[+RAMP][:X0-X1]`, e.g. `global:3%@1h` (a 3 % step of global stiffness
//! one hour in), `global:0.05@10d+30d` (a ramp to 5 % over 30 days from day 10),
//! `local:30%@0s:2.8-3.2` (30 % EI loss in the elements between 2.8 m and 3.2 m from the start).

use crate::config::simulator::{DamageKind, DamageScenario};

/// Parse one damage spec.
pub fn parse(spec: &str) -> Result<DamageScenario, String> {
    let err =
        |m: &str| format!("bad --damage '{spec}': {m} (e.g. global:3%@1h, local:30%@0s:2.8-3.2)");
    let (kind, rest) = spec
        .split_once(':')
        .ok_or_else(|| err("missing ':' after the kind"))?;
    let kind = match kind {
        "global" => DamageKind::Global,
        "local" => DamageKind::Local,
        _ => return Err(err("kind must be global or local")),
    };
    let (loss, rest) = rest
        .split_once('@')
        .ok_or_else(|| err("missing '@START'"))?;
    let loss = match loss.strip_suffix('%') {
        Some(p) => p.parse::<f64>().map(|v| v / 100.0),
        None => loss.parse::<f64>(),
    }
    .map_err(|_| err("loss must be a fraction (0.03) or a percentage (3%)"))?;
    if !(0.0..1.0).contains(&loss) {
        return Err(err("loss must be in [0, 1)"));
    }
    let (timing, zone) = match rest.split_once(':') {
        Some((t, z)) => (t, Some(z)),
        None => (rest, None),
    };
    let (start, ramp) = match timing.split_once('+') {
        Some((s, r)) => (s, Some(r)),
        None => (timing, None),
    };
    let start_s = super::parse_duration_s(start).map_err(|e| err(&e))?;
    let ramp_s = match ramp {
        Some(r) => super::parse_duration_s(r).map_err(|e| err(&e))?,
        None => 0.0,
    };
    let (x_start_m, x_end_m) = match (kind, zone) {
        (DamageKind::Local, Some(z)) => {
            let (a, b) = z
                .split_once('-')
                .ok_or_else(|| err("zone must be X0-X1 in m"))?;
            let a: f64 = a.parse().map_err(|_| err("zone start is not a number"))?;
            let b: f64 = b.parse().map_err(|_| err("zone end is not a number"))?;
            if b <= a {
                return Err(err("zone end must be after its start"));
            }
            (a, b)
        }
        (DamageKind::Local, None) => return Err(err("local damage needs a zone :X0-X1")),
        (DamageKind::Global, Some(_)) => return Err(err("global damage takes no zone")),
        (DamageKind::Global, None) => (0.0, 0.0),
    };
    Ok(DamageScenario {
        kind,
        start_s,
        ramp_s,
        loss,
        x_start_m,
        x_end_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_steps_ramps_and_zones() {
        let d = parse("global:3%@1h").unwrap();
        assert_eq!(d.kind, DamageKind::Global);
        assert!((d.loss - 0.03).abs() < 1e-15);
        assert_eq!(d.start_s, 3600.0);
        assert_eq!(d.ramp_s, 0.0);
        let d = parse("global:0.05@10d+30d").unwrap();
        assert_eq!(d.start_s, 864000.0);
        assert_eq!(d.ramp_s, 2592000.0);
        let d = parse("local:30%@0s:2.8-3.2").unwrap();
        assert_eq!((d.x_start_m, d.x_end_m), (2.8, 3.2));
    }

    #[test]
    fn rejects_bad_specs_specifically() {
        assert!(parse("global").unwrap_err().contains("missing ':'"));
        assert!(parse("global:150%@0s").unwrap_err().contains("[0, 1)"));
        assert!(parse("local:30%@0s").unwrap_err().contains("zone"));
        assert!(
            parse("shear:3%@0s")
                .unwrap_err()
                .contains("global or local")
        );
    }
}
