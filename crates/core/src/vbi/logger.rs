//! What the data logger does to the signals before they are written: its anti-alias low-pass
//! and its own units.
//!
//! A SiWIM logger exports its channels through an anti-alias filter with a 35 Hz cut-off and in
//! logger units (peaks of 0.1–1.0 for a truck) whose scale to strain the operator may not know
//! (issue 14). The engine must work on that, so the simulator can do it too
//! (`hazards.antialias`, `hazards.logger_strain_per_unit`).
//!
//! **Filter.** The Butterworth low-pass of order N with −3 dB at f_c, discretised at the sample
//! rate by the bilinear transform prewarped at f_c: the one design of the `signal` room
//! ([`crate::signal::butter::ButterworthLowpass`], its closed-form gain and group delay tested
//! there), which the engine's equaliser inverts when the site file declares the same filter
//! (`[wim] logger_lowpass`, docs/wim.md). Sections run in f64, one state per channel carried
//! across blocks; the state starts at the steady state of the first sample (no start-up
//! transient). The digital filter at 512 Hz stands in for the logger's analogue one: they agree
//! to within the warping (tan(πf/f_s) vs πf/f_s), 0.01 in gain up to the cut-off at 512 Hz;
//! above it the digital roll-off is steeper (zero gain at Nyquist).

use super::VbiError;
use crate::config::ChannelKind;
use crate::config::simulator::AntiAliasConfig;
use crate::config::{SimulatorConfig, Site};
use crate::signal::butter::{ButterworthLowpass, LowpassState};

/// What the logger does to each block: filter every channel, then write strain channels in its
/// units.
#[derive(Debug, Clone)]
pub struct LoggerStage {
    filter: Option<ButterworthLowpass>,
    /// Each channel's filter state, from its first sample.
    states: Vec<Option<LowpassState>>,
    /// Factor applied to each channel after the filter (1/strain_per_unit on strain channels).
    scale: Vec<f64>,
}

impl LoggerStage {
    /// The stage for the site's hazards, `None` when neither the filter nor logger units are on
    /// (the default: blocks pass untouched). A filter the signal room cannot design (the
    /// config's validation refuses it first) is a setup error.
    pub fn new(site: &Site, sim: &SimulatorConfig) -> Result<Option<Self>, VbiError> {
        let h = &sim.hazards;
        if h.antialias.is_none() && h.logger_strain_per_unit.is_none() {
            return Ok(None);
        }
        let fs = f64::from(site.sample_rate_hz);
        let filter = h
            .antialias
            .as_ref()
            .map(|a: &AntiAliasConfig| ButterworthLowpass::new(a.order, a.cutoff_hz, fs))
            .transpose()
            .map_err(|e| VbiError::Setup(format!("hazards.antialias: {e}")))?;
        let scale = site
            .channels
            .iter()
            .map(|c| match (c.kind, h.logger_strain_per_unit) {
                (ChannelKind::Strain, Some(u)) => 1.0 / u,
                _ => 1.0,
            })
            .collect();
        Ok(Some(LoggerStage {
            filter,
            states: vec![None; site.channels.len()],
            scale,
        }))
    }

    /// Filter and scale one block in place (`samples[channel][k]`, site channel order).
    pub fn apply(&mut self, samples: &mut [Vec<f32>]) {
        for ((ch, st), scale) in samples.iter_mut().zip(&mut self.states).zip(&self.scale) {
            if let Some(f) = &self.filter {
                let Some(&x0) = ch.first() else {
                    continue;
                };
                let st = st.get_or_insert_with(|| LowpassState::steady(f, f64::from(x0)));
                for x in ch.iter_mut() {
                    *x = (st.step(f, f64::from(*x)) * scale) as f32;
                }
            } else if *scale != 1.0 {
                ch.iter_mut()
                    .for_each(|x| *x = (f64::from(*x) * scale) as f32);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Filtering a sine through the stage in blocks reproduces the gain (the state carries over
    /// block boundaries), and a constant passes unchanged from the first sample; logger units
    /// divide strain channels by strain_per_unit.
    #[test]
    fn stage_filters_across_blocks_and_scales() {
        let site = Site::default_site();
        let mut sim = crate::config::Config::default_config().simulator;
        sim.hazards.antialias = Some(AntiAliasConfig {
            cutoff_hz: 35.0,
            order: 4,
        });
        sim.hazards.logger_strain_per_unit = Some(1e-4);
        let mut st = LoggerStage::new(&site, &sim).unwrap().unwrap();
        let fs = 512.0;
        let nch = site.channels.len();
        let hz = 40.0;
        let mut out = Vec::new();
        for b in 0..8 {
            let mut s: Vec<Vec<f32>> = (0..nch)
                .map(|c| {
                    (0..512)
                        .map(|k| {
                            let t = (b * 512 + k) as f64 / fs;
                            if c == 0 {
                                (1e-5 * (std::f64::consts::TAU * hz * t).sin()) as f32
                            } else {
                                2e-5
                            }
                        })
                        .collect()
                })
                .collect();
            st.apply(&mut s);
            assert!(
                s[1].iter().all(|x| (f64::from(*x) - 0.2).abs() < 1e-6),
                "constant through"
            );
            out.extend(s[0].iter().map(|x| f64::from(*x)));
        }
        // Amplitude over the last 4 blocks (transient gone) vs closed-form gain × 1e-5 / 1e-4.
        let tail = &out[4 * 512..];
        let amp = tail.iter().cloned().fold(0.0f64, |m, x| m.max(x.abs()));
        let want = ButterworthLowpass::new(4, 35.0, fs)
            .unwrap()
            .closed_form_gain(hz)
            * 0.1;
        assert!((amp / want - 1.0).abs() < 0.01, "{amp} vs {want}");
    }
}
