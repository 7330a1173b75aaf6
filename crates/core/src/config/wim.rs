//! The `[wim]` section of the site file: tuning of the B-WIM engine.
//!
//! Every field has a default that works on the default site, so a site file may leave the section
//! out. Values are SI (strain as a plain ratio, N, m, s); the engine reads them through
//! [`crate::config::Site::wim`].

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
    /// Absolute trigger level on the lane's weighing sum, strain.
    pub trigger_on_strain: f64,
    /// Trigger level in multiples of the idle noise σ of the weighing sum (the larger one wins).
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
    /// |strain| above this counts as saturated.
    pub saturation_strain: f64,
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
    /// An axle the Moses solve gives less than this (or less than 5 % of the heaviest axle) is
    /// a ghost of the deck's vibration on the FAD sensors and is dropped, N.
    pub min_axle_load_n: f64,
    /// Starting width (σ along the lane) of one wheel's local response on a FAD gauge for the
    /// joint axle-time fit (`wim::fadfit`), m; the fit refines it per event.
    pub fad_kernel_width_m: f64,
    /// Calibration trucks per speed band of the acceleration line (bands overlap by half;
    /// fewer than two bands' worth of trucks, or 0: one line for all speeds).
    pub accel_band_trucks: usize,
}

impl Default for WimConfig {
    fn default() -> Self {
        Self {
            trigger_on_strain: 4e-6,
            trigger_k_sigma: 8.0,
            release_ratio: 0.5,
            min_idle_s: 0.25,
            pre_margin_s: 0.2,
            post_margin_s: 0.25,
            max_event_s: 8.0,
            offset_time_constant_s: 2.0,
            saturation_strain: 2e-3,
            group_spacing_m: 2.0,
            min_axle_spacing_m: 0.9,
            max_axle_spacing_m: 12.0,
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
            min_axle_load_n: 6.0e3,
            fad_kernel_width_m: 0.15,
            accel_band_trucks: 4,
        }
    }
}

impl WimConfig {
    /// Problems with the values, as `field: message`.
    pub fn validate(&self) -> Vec<String> {
        let mut p = Vec::new();
        let positive = [
            ("trigger_on_strain", self.trigger_on_strain),
            ("min_idle_s", self.min_idle_s),
            ("max_event_s", self.max_event_s),
            ("offset_time_constant_s", self.offset_time_constant_s),
            ("saturation_strain", self.saturation_strain),
            ("group_spacing_m", self.group_spacing_m),
            ("min_axle_spacing_m", self.min_axle_spacing_m),
            ("max_axle_spacing_m", self.max_axle_spacing_m),
            ("speed_mismatch_ratio", self.speed_mismatch_ratio),
            ("condition_threshold", self.condition_threshold),
            ("overload_axle_n", self.overload_axle_n),
            ("overload_gvw_n", self.overload_gvw_n),
            ("poor_fit_ratio", self.poor_fit_ratio),
            ("fad_kernel_width_m", self.fad_kernel_width_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                p.push(format!("wim.{name}: must be a positive number, got {v}"));
            }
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
