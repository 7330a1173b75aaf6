//! The analysis of one event of a configured site: the settings that follow from the site (the
//! sample rate, the span, the position of the lane's acceleration source) around the empty
//! bridge's first frequency, which the caller states. The analysis builds no bridge model: the
//! frequency comes from whoever has one (`harness::analysis_for` takes it from the simulator's
//! beam; `bridgewatch analyze` and the API's `/vehicles/{id}/analysis` call that).

use crate::config::Site;
use crate::model::{EventSignals, VehicleRecord};

use super::{AnalysisError, AnalysisParams, EventAnalysis, analyze_signals};

/// The analysis settings of `site` around its empty-bridge first frequency `first_hz`.
pub fn params_for_site(site: &Site, first_hz: f64) -> AnalysisParams {
    AnalysisParams::for_bridge(first_hz, f64::from(site.sample_rate_hz))
}

/// Position of the lane's acceleration source channel (where the analysed signal comes from).
pub fn sensor_x_m(site: &Site, lane: u8) -> Result<f64, AnalysisError> {
    let src = site
        .wim
        .accel_sources
        .iter()
        .find(|a| a.lane == lane)
        .ok_or_else(|| {
            AnalysisError::Site(format!(
                "lane {lane} has no acceleration source in the site's [wim]"
            ))
        })?;
    let ch = site
        .channels
        .iter()
        .find(|c| c.id == src.channel)
        .ok_or_else(|| {
            AnalysisError::Site(format!(
                "acceleration source channel {} not in the site",
                src.channel
            ))
        })?;
    Ok(ch.x_m)
}

/// The analysis of one event of `site` whose empty bridge's first frequency is `first_hz` (the
/// same call for a recording, the database or the API).
pub fn analysis_for(
    site: &Site,
    first_hz: f64,
    record: &VehicleRecord,
    signals: &EventSignals,
) -> Result<EventAnalysis, AnalysisError> {
    let params = params_for_site(site, first_hz);
    let x_s = sensor_x_m(site, record.lane)?;
    analyze_signals(signals, record, site.bridge.length_m(), x_s, &params)
}
