//! The `[wim]` section of the site file: tuning of the B-WIM engine.
//!
//! Every field has a default that works on the default site, so a site file may leave the section
//! out. Lengths, times and loads are SI (m, s, N); there is no strain level here: every detection
//! threshold is relative to what the engine measures (a channel's own idle noise, the event's
//! peak, the Moses solve's heaviest axle), so a site whose channels are in the logger's own units,
//! with a scale that may be unknown, is weighed unchanged (the calibration absorbs the scale).
//! The absolute keys of earlier versions (`trigger_on_strain`, `saturation_strain`,
//! `min_axle_load_n`) are refused with a message saying what replaced them. The engine reads the
//! section through [`crate::config::Site::wim`].

use serde::{Deserialize, Serialize};

/// Which strain channel of a lane feeds acceleration B-WIM (seed-000 §2.4 uses sensor 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccelSource {
    pub lane: u8,
    /// A strain channel (derived acceleration) or an acceleration channel (used as measured).
    pub channel: u16,
}

/// Tuning of the B-WIM engine (see docs/wim.md for the meaning of every value).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WimConfig {
    /// Removed (an absolute strain level): the trigger is `trigger_k_sigma` × the lane's idle
    /// noise. Present only to refuse it with a clear message.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trigger_on_strain: Option<f64>,
    /// Trigger level in multiples of the idle noise σ of the lane's weighing sum.
    pub trigger_k_sigma: f64,
    /// Release level as a fraction of the trigger level (hysteresis).
    pub release_ratio: f64,
    /// Time the signal must stay below the release level to end an event, s.
    pub min_idle_s: f64,
    /// Samples kept before the trigger, s.
    pub pre_margin_s: f64,
    /// Samples kept after the release, s.
    pub post_margin_s: f64,
    /// Longest event accepted, s; longer ones are rejected (`too_long`).
    pub max_event_s: f64,
    /// Time constant of the zero-level tracker, s.
    pub offset_time_constant_s: f64,
    /// Removed (an absolute strain level): see `saturation_level`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub saturation_strain: Option<f64>,
    /// The logger's full scale on strain channels, in the channels' own units: |x| at or above
    /// it counts as saturated. None (the default): only the logger's validity flag and
    /// non-finite values mark a sample invalid.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub saturation_level: Option<f64>,
    /// A weighing or FAD channel whose response over an event stays below this many of its own
    /// idle-noise σ is noise-only in that event (dead when its history says it should respond).
    pub dead_channel_k_sigma: f64,
    /// Axles closer than this form a group, m.
    pub group_spacing_m: f64,
    /// Closest axles the detector separates, m.
    pub min_axle_spacing_m: f64,
    /// A gap between consecutive axles above this separates two vehicles, m.
    pub max_axle_spacing_m: f64,
    /// Relative disagreement of the two speed estimates that raises SPEED_MISMATCH.
    pub speed_mismatch_ratio: f64,
    /// Condition number of the Moses matrix above which Tikhonov regularisation is applied.
    pub condition_threshold: f64,
    /// Tikhonov parameter relative to the largest singular value of the Moses matrix.
    pub tikhonov_relative: f64,
    /// Legal limit on a single axle, N.
    pub overload_axle_n: f64,
    /// Legal limit on the gross weight, N.
    pub overload_gvw_n: f64,
    /// POOR_FIT when the reduced χ² exceeds this multiple of its running mean (SiWIM: 3).
    pub poor_fit_ratio: f64,
    /// Savitzky–Golay window for the second derivative (odd number of samples).
    pub accel_sg_window: usize,
    /// Acceleration B-WIM source per lane; lanes not listed get no acceleration result.
    pub accel_sources: Vec<AccelSource>,
    /// An event is another lane's cross-talk when its weighing-sum peak is below this fraction
    /// of an overlapping lane's and its FAD peaks are weaker relative to that sum.
    pub cross_talk_ratio: f64,
    /// Band searched for the first natural frequency in the free vibration after a vehicle, Hz.
    pub free_vibration_band_hz: [f64; 2],
    /// Shortest free-vibration record fitted, s.
    pub free_vibration_min_s: f64,
    /// Removed (an absolute load): see `ghost_axle_ratio`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_axle_load_n: Option<f64>,
    /// An axle the Moses solve gives less than this fraction of the heaviest axle of the event,
    /// or less than `ghost_axle_k_se` standard errors of its own load, is a ghost of the deck's
    /// vibration on the FAD sensors and is dropped.
    pub ghost_axle_ratio: f64,
    /// See `ghost_axle_ratio`: standard errors (from the Moses residual) an axle's load must reach.
    pub ghost_axle_k_se: f64,
    /// Starting width (σ along the lane) of one wheel's local response on a FAD gauge for the
    /// joint axle-time fit (`wim::fadfit`), m; the fit refines it per event.
    pub fad_kernel_width_m: f64,
    /// Calibration trucks per speed band of the acceleration line (bands overlap by half;
    /// fewer than two bands' worth of trucks, or 0: one line for all speeds).
    pub accel_band_trucks: usize,
    /// Weighing gauges shared by several lanes, before a calibration has measured each gauge's
    /// share of each lane's load: the prior share of a gauge at transverse distance d from the
    /// lane's centreline, exp(−d²/2b²) with b this, normalised over the lane's gauges, m. The
    /// calibration replaces it with the measured shares (`wim::calibrate::transverse_shares`).
    pub transverse_spread_m: f64,
    /// Lanes that share weighing gauges are separated sample by sample by the least-squares
    /// solve of the gauges' readings on the lanes' shares; above this condition number of the
    /// share matrix the lanes cannot be told apart and an event that overlaps one on a lane
    /// sharing its gauges is refused (`weigh_failed`, the detail says so).
    pub transverse_condition_max: f64,
    /// What the logger does to its signals before it exports them: its anti-alias low-pass, a
    /// property of the site (SiWIM documents its filter). When declared, the engine equalises
    /// the filter out of each event's FAD signals before the axle detector (`signal::equalise`,
    /// docs/wim.md); absent (the default), no equalisation.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub logger_lowpass: Option<LoggerLowpass>,
}

/// The kind of a declared logger low-pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LowpassKind {
    /// A Butterworth low-pass (maximally flat), as SiWIM and most WIM loggers use.
    Butterworth,
}

/// A logger's anti-alias low-pass as the site file declares it:
/// `logger_lowpass = { kind = "butterworth", order = 4, cutoff_hz = 35.0 }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoggerLowpass {
    pub kind: LowpassKind,
    /// Filter order (4 = 24 dB/octave), 1..=8.
    pub order: u32,
    /// −3 dB frequency, Hz, below the Nyquist frequency.
    pub cutoff_hz: f64,
}

/// Problems with a Butterworth low-pass declared at `path` (`hazards.antialias`,
/// `wim.logger_lowpass`): the cut-off positive and below the Nyquist frequency of
/// `sample_rate_hz` (when known), the order 1..=8 (what `signal::butter` designs).
pub(crate) fn check_lowpass(
    path: &str,
    cutoff_hz: f64,
    order: u32,
    sample_rate_hz: Option<u32>,
    out: &mut Vec<String>,
) {
    if !(cutoff_hz > 0.0 && cutoff_hz.is_finite()) {
        out.push(format!("{path}.cutoff_hz must be > 0, got {cutoff_hz}"));
    } else if let Some(fs) = sample_rate_hz
        && !(cutoff_hz < 0.5 * f64::from(fs))
    {
        out.push(format!(
            "{path}.cutoff_hz {cutoff_hz} must be below the Nyquist frequency {} Hz",
            0.5 * f64::from(fs)
        ));
    }
    if !(1..=8).contains(&order) {
        out.push(format!("{path}.order must be 1..=8, got {order}"));
    }
}

impl Default for WimConfig {
    fn default() -> Self {
        Self {
            trigger_on_strain: None,
            trigger_k_sigma: 8.0,
            release_ratio: 0.5,
            min_idle_s: 0.25,
            pre_margin_s: 0.2,
            post_margin_s: 0.25,
            max_event_s: 8.0,
            offset_time_constant_s: 2.0,
            saturation_strain: None,
            saturation_level: None,
            dead_channel_k_sigma: 6.0,
            group_spacing_m: 2.0,
            min_axle_spacing_m: 0.9,
            max_axle_spacing_m: 9.0,
            speed_mismatch_ratio: 0.02,
            condition_threshold: 30.0,
            tikhonov_relative: 0.05,
            overload_axle_n: 11.5e3 * crate::model::G,
            overload_gvw_n: 44.0e3 * crate::model::G,
            poor_fit_ratio: 3.0,
            accel_sg_window: 11,
            accel_sources: vec![
                AccelSource {
                    lane: 1,
                    channel: 6,
                },
                AccelSource {
                    lane: 2,
                    channel: 14,
                },
            ],
            cross_talk_ratio: 0.3,
            free_vibration_band_hz: [8.0, 80.0],
            free_vibration_min_s: 0.12,
            min_axle_load_n: None,
            ghost_axle_ratio: 0.05,
            ghost_axle_k_se: 2.0,
            fad_kernel_width_m: 0.15,
            accel_band_trucks: 4,
            transverse_spread_m: 1.5,
            transverse_condition_max: 30.0,
            logger_lowpass: None,
        }
    }
}

impl WimConfig {
    /// Problems with the values, as `field: message` (`sample_rate_hz`: the site's, for the
    /// logger low-pass's Nyquist check).
    pub fn validate(&self, sample_rate_hz: u32) -> Vec<String> {
        let mut p = Vec::new();
        if let Some(lp) = &self.logger_lowpass {
            check_lowpass(
                "wim.logger_lowpass",
                lp.cutoff_hz,
                lp.order,
                Some(sample_rate_hz),
                &mut p,
            );
        }
        let positive = [
            ("trigger_k_sigma", self.trigger_k_sigma),
            ("dead_channel_k_sigma", self.dead_channel_k_sigma),
            ("min_idle_s", self.min_idle_s),
            ("max_event_s", self.max_event_s),
            ("offset_time_constant_s", self.offset_time_constant_s),
            ("group_spacing_m", self.group_spacing_m),
            ("min_axle_spacing_m", self.min_axle_spacing_m),
            ("max_axle_spacing_m", self.max_axle_spacing_m),
            ("speed_mismatch_ratio", self.speed_mismatch_ratio),
            ("condition_threshold", self.condition_threshold),
            ("overload_axle_n", self.overload_axle_n),
            ("overload_gvw_n", self.overload_gvw_n),
            ("poor_fit_ratio", self.poor_fit_ratio),
            ("fad_kernel_width_m", self.fad_kernel_width_m),
            ("transverse_spread_m", self.transverse_spread_m),
            ("transverse_condition_max", self.transverse_condition_max),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                p.push(format!("wim.{name}: must be a positive number, got {v}"));
            }
        }
        let removed = [
            (
                "trigger_on_strain",
                self.trigger_on_strain,
                "the trigger is trigger_k_sigma × the lane's idle noise σ",
            ),
            (
                "saturation_strain",
                self.saturation_strain,
                "set saturation_level, the logger's full scale in the channels' own units",
            ),
            (
                "min_axle_load_n",
                self.min_axle_load_n,
                "ghost axles are judged by ghost_axle_ratio (of the heaviest axle) and \
                 ghost_axle_k_se (standard errors of the load)",
            ),
        ];
        for (name, v, instead) in removed {
            if v.is_some() {
                p.push(format!(
                    "wim.{name}: removed (an absolute level that only fits one site's units); \
                     {instead} (docs/wim.md)"
                ));
            }
        }
        if let Some(s) = self.saturation_level
            && !(s.is_finite() && s > 0.0)
        {
            p.push(format!(
                "wim.saturation_level: must be a positive number, got {s}"
            ));
        }
        if !(self.ghost_axle_ratio >= 0.0 && self.ghost_axle_ratio < 1.0) {
            p.push(format!(
                "wim.ghost_axle_ratio: must be in [0, 1), got {}",
                self.ghost_axle_ratio
            ));
        }
        if !(self.ghost_axle_k_se >= 0.0 && self.ghost_axle_k_se.is_finite()) {
            p.push(format!(
                "wim.ghost_axle_k_se: must be ≥ 0, got {}",
                self.ghost_axle_k_se
            ));
        }
        if !(self.cross_talk_ratio > 0.0 && self.cross_talk_ratio < 1.0) {
            p.push(format!(
                "wim.cross_talk_ratio: must be in (0, 1), got {}",
                self.cross_talk_ratio
            ));
        }
        let [lo, hi] = self.free_vibration_band_hz;
        if !(lo > 0.0 && lo < hi && hi.is_finite()) {
            p.push(format!(
                "wim.free_vibration_band_hz: need 0 < low < high, got [{lo}, {hi}]"
            ));
        }
        if !(self.free_vibration_min_s > 0.0 && self.free_vibration_min_s.is_finite()) {
            p.push(format!(
                "wim.free_vibration_min_s: must be positive, got {}",
                self.free_vibration_min_s
            ));
        }
        if !(0.0..1.0).contains(&self.release_ratio) {
            p.push(format!(
                "wim.release_ratio: must be in [0, 1), got {}",
                self.release_ratio
            ));
        }
        if self.pre_margin_s < 0.0 || self.post_margin_s < 0.0 {
            p.push("wim.pre_margin_s/post_margin_s: must not be negative".into());
        }
        if self.accel_sg_window < 5 || self.accel_sg_window.is_multiple_of(2) {
            p.push(format!(
                "wim.accel_sg_window: must be odd and at least 5, got {}",
                self.accel_sg_window
            ));
        }
        p
    }
}

impl WimConfig {
    /// The section fitted to a validated site's `lanes` and `channels`. `accel_sources` as
    /// written must name the site's lanes and channels (problems into `out`); left at its
    /// default (the Šentvid layout: lane 1 on channel 6, lane 2 on channel 14) it keeps only the
    /// entries whose lane exists and whose channel is one of that lane's strain weighing
    /// channels or an acceleration channel, so a one-lane or a four-lane site needs no `[wim]`.
    pub(crate) fn for_site(
        &self,
        lanes: &[super::Lane],
        channels: &[super::Channel],
        out: &mut Vec<String>,
    ) -> WimConfig {
        use super::{ChannelKind, ChannelRole};
        let mut cfg = self.clone();
        let fits = |a: &AccelSource| {
            let ch = channels.iter().find(|c| c.id == a.channel);
            lanes.iter().any(|l| l.id == a.lane)
                && ch.is_some_and(|c| {
                    c.kind == ChannelKind::Acceleration
                        || (c.kind == ChannelKind::Strain
                            && c.role == ChannelRole::Weighing
                            && c.lanes.contains(&a.lane))
                })
        };
        if self.accel_sources == WimConfig::default().accel_sources {
            cfg.accel_sources.retain(fits);
        } else {
            for (k, a) in self.accel_sources.iter().enumerate() {
                if !lanes.iter().any(|l| l.id == a.lane) {
                    out.push(format!(
                        "wim.accel_sources[{k}].lane: unknown lane {}",
                        a.lane
                    ));
                }
                match channels.iter().find(|c| c.id == a.channel) {
                    None => out.push(format!(
                        "wim.accel_sources[{k}].channel: unknown channel {}",
                        a.channel
                    )),
                    Some(c) if c.kind == ChannelKind::Deflection => out.push(format!(
                        "wim.accel_sources[{k}].channel: channel {} is a deflection channel \
                         (a strain or an acceleration channel is needed)",
                        a.channel
                    )),
                    Some(_) => {}
                }
            }
        }
        cfg
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_removed_absolute_keys_are_refused_by_name() {
        // A site file of an earlier version: it still parses, and the check names what replaced
        // each absolute level.
        let old: WimConfig = toml::from_str(
            "trigger_on_strain = 4e-6\nsaturation_strain = 2e-3\nmin_axle_load_n = 6000.0\n",
        )
        .unwrap();
        let p = old.validate(512);
        assert_eq!(p.len(), 3, "{p:?}");
        assert!(
            p[0].starts_with("wim.trigger_on_strain: removed") && p[0].contains("trigger_k_sigma")
        );
        assert!(
            p[1].starts_with("wim.saturation_strain: removed") && p[1].contains("saturation_level")
        );
        assert!(
            p[2].starts_with("wim.min_axle_load_n: removed") && p[2].contains("ghost_axle_ratio")
        );
        // The defaults are valid and carry no absolute level; a full scale in logger units is.
        assert!(WimConfig::default().validate(512).is_empty());
        let logger: WimConfig = toml::from_str("saturation_level = 1.2").unwrap();
        assert!(logger.validate(512).is_empty());
        let bad: WimConfig = toml::from_str("saturation_level = -1.0").unwrap();
        assert_eq!(bad.validate(512).len(), 1);
    }

    #[test]
    fn the_logger_lowpass_is_declared_and_checked() {
        let ok: WimConfig = toml::from_str(
            "logger_lowpass = { kind = \"butterworth\", order = 4, cutoff_hz = 35.0 }",
        )
        .unwrap();
        assert_eq!(
            ok.logger_lowpass,
            Some(LoggerLowpass {
                kind: LowpassKind::Butterworth,
                order: 4,
                cutoff_hz: 35.0
            })
        );
        assert!(ok.validate(512).is_empty());
        // 35 Hz is above the Nyquist frequency of a 64 Hz logger; order 0; a negative cut-off.
        assert_eq!(
            ok.validate(64),
            vec![
                "wim.logger_lowpass.cutoff_hz 35 must be below the Nyquist frequency 32 Hz"
                    .to_string()
            ]
        );
        let bad: WimConfig = toml::from_str(
            "logger_lowpass = { kind = \"butterworth\", order = 0, cutoff_hz = -1.0 }",
        )
        .unwrap();
        assert_eq!(
            bad.validate(512),
            vec![
                "wim.logger_lowpass.cutoff_hz must be > 0, got -1".to_string(),
                "wim.logger_lowpass.order must be 1..=8, got 0".to_string()
            ]
        );
        // An unknown kind, a missing key and an unknown key are parse errors naming them.
        let e = toml::from_str::<WimConfig>(
            "logger_lowpass = { kind = \"bessel\", order = 4, cutoff_hz = 35.0 }",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("bessel") && e.contains("butterworth"), "{e}");
        let e =
            toml::from_str::<WimConfig>("logger_lowpass = { kind = \"butterworth\", order = 4 }")
                .unwrap_err()
                .to_string();
        assert!(e.contains("cutoff_hz"), "{e}");
        let e = toml::from_str::<WimConfig>(
            "logger_lowpass = { kind = \"butterworth\", order = 4, cutoff_hz = 35.0, q = 1 }",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("q"), "{e}");
    }
}
