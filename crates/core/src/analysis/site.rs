//! The analysis of one event of a configured site: the settings that follow from the site (the
//! empty-bridge first frequency of its model, the position of the lane's acceleration source)
//! and the one call that `bridgewatch analyze` and the API's `/vehicles/{id}/analysis` share.

use crate::config::Site;
use crate::model::{EventSignals, VehicleRecord};
use crate::vbi::beam::Beam;

use super::{AnalysisError, AnalysisParams, EventAnalysis, analyze_signals};

/// The empty-bridge first frequency of the site's model and the analysis settings around it.
pub fn params_for_site(site: &Site) -> Result<AnalysisParams, AnalysisError> {
    let model = |reason: String| AnalysisError::Site(format!("bridge model: {reason}"));
    let beam = Beam::new(&site.bridge, None).map_err(|e| model(e.to_string()))?;
    let modal = beam
        .modal(1.0, site.bridge.damping_ratio, site.bridge.damping_modes)
        .map_err(|e| model(e.to_string()))?;
    let f1 = *modal
        .frequencies_hz()
        .first()
        .ok_or_else(|| model("no mode".into()))?;
    Ok(AnalysisParams::for_bridge(
        f1,
        f64::from(site.sample_rate_hz),
    ))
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

/// The analysis of one event of `site` (the same call for a recording, the database or the API).
pub fn analysis_for(
    site: &Site,
    record: &VehicleRecord,
    signals: &EventSignals,
) -> Result<EventAnalysis, AnalysisError> {
    let params = params_for_site(site)?;
    let x_s = sensor_x_m(site, record.lane)?;
    analyze_signals(signals, record, site.bridge.length_m(), x_s, &params)
}
