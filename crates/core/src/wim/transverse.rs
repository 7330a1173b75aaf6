//! Weighing gauges shared by several lanes: each lane's own response, separated.
//!
//! On a slab every mid-span gauge sees every lane (the deck spreads a wheel's load across its
//! width), so a site may let a weighing channel serve several lanes (`lanes = [1, 2]`). Lanes
//! linked by shared gauges form a *group*; within a group gauge c reads, at every sample,
//! x_c = Σ_k S_ck·R_k, where R_k is lane k's response and S_ck the gauge's **transverse factor**
//! for lane k: its share of lane k's response, normalised so that Σ_c S_ck = 1 over the group's
//! gauges (then R_k is what the plain sum of the group's gauges reads when lane k alone is
//! loaded, the quantity every influence line of the lane describes). The engine weighs each lane
//! on R = P·x with P = (SᵀS)⁻¹Sᵀ, the least-squares separation of the gauges' readings into the
//! lanes' responses, solved jointly for all lanes of the group at every sample: two vehicles side
//! by side on lanes that share every gauge are each weighed on their own lane's response. This
//! is the transverse extension of Moses' method (Quilligan 2003, "Bridge weigh-in-motion:
//! development of a 2-D multi-vehicle algorithm", KTH, §4: one influence surface per lane; here
//! the surface is the product of the lane's influence line and the gauges' transverse factors,
//! exact for a deck whose transverse distribution does not change along the span).
//!
//! The factors come from a calibration (`wim::calibrate::transverse_shares`: each gauge's
//! least-squares share of the group's sum over the lane's calibration passes, from a campaign or
//! from simulator truth); before one, a prior: exp(−d²/2b²) of the gauge's transverse distance d
//! from the lane's centreline (b = `wim.transverse_spread_m`), over the gauges that serve the
//! lane. When S is ill-conditioned (cond > `wim.transverse_condition_max`: the lanes' gauges see
//! them alike) no separation is trusted: each lane weighs the plain sum of its own gauges and an
//! event that overlaps an event of a lane of its group is refused (`weigh_failed`, the detail
//! naming the lanes and the condition number), because its loads cannot be told from the other
//! lane's. A lane whose gauges serve it alone is weighed on their plain sum, as it always was.

use super::calibration::Calibration;
use crate::config::Site;
use nalgebra::DMatrix;

/// How one lane reads its response from the site's channels.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct LaneWeights {
    /// Channel ids, in site order.
    pub channels: Vec<u16>,
    /// The weight of each (a row of P, or 1 for a plain sum).
    pub weights: Vec<f64>,
    /// The other lanes of its group when they could not be separated from it, with the share
    /// matrix's condition number: an overlapping event of theirs refuses this lane's.
    pub inseparable: Option<(Vec<u8>, f64)>,
}

/// The group of lanes (by site index) linked to lane `k` through shared weighing channels.
pub(crate) fn group(site: &Site, k: usize) -> Vec<usize> {
    let mut members = vec![k];
    let mut i = 0;
    while i < members.len() {
        let a = &site.lanes[members[i]];
        for (j, b) in site.lanes.iter().enumerate() {
            if !members.contains(&j)
                && a.weighing_channels
                    .iter()
                    .any(|c| b.weighing_channels.contains(c))
            {
                members.push(j);
            }
        }
        i += 1;
    }
    members.sort_unstable();
    members
}

/// The weighing channels of a group's lanes, in site order.
pub(crate) fn group_gauges(site: &Site, members: &[usize]) -> Vec<u16> {
    site.channels
        .iter()
        .map(|c| c.id)
        .filter(|c| {
            members
                .iter()
                .any(|&j| site.lanes[j].weighing_channels.contains(c))
        })
        .collect()
}

/// Lane `k`'s prior share of each of `gauges`: exp(−d²/2b²), zero on gauges not serving it,
/// normalised to sum 1.
fn prior_shares(site: &Site, k: usize, gauges: &[u16]) -> Vec<f64> {
    let lane = &site.lanes[k];
    let b = site.wim.transverse_spread_m;
    let raw: Vec<f64> = gauges
        .iter()
        .map(|c| match site.channel(*c) {
            Some(ch) if lane.weighing_channels.contains(c) => {
                (-0.5 * ((ch.y_m - lane.y_m) / b).powi(2)).exp()
            }
            _ => 0.0,
        })
        .collect();
    normalised(raw)
}

fn normalised(raw: Vec<f64>) -> Vec<f64> {
    let total: f64 = raw.iter().sum();
    if total.is_finite() && total > 0.0 {
        raw.into_iter().map(|x| x / total).collect()
    } else {
        raw
    }
}

/// Lane `k`'s shares of `gauges`: the calibration's (a gauge it does not list: 0), else the prior.
fn shares(site: &Site, cal: Option<&Calibration>, k: usize, gauges: &[u16]) -> Vec<f64> {
    let id = site.lanes[k].id;
    match cal
        .and_then(|c| c.lane(id))
        .filter(|l| !l.transverse.is_empty())
    {
        Some(l) => normalised(
            gauges
                .iter()
                .map(|c| {
                    l.transverse
                        .iter()
                        .find(|s| s.channel == *c)
                        .map_or(0.0, |s| s.share)
                })
                .collect(),
        ),
        None => prior_shares(site, k, gauges),
    }
}

/// The transverse share matrix of a group (gauges × lanes) and its 2-norm condition number.
pub(crate) fn share_matrix(
    site: &Site,
    cal: Option<&Calibration>,
    members: &[usize],
    gauges: &[u16],
) -> (DMatrix<f64>, f64) {
    let cols: Vec<Vec<f64>> = members
        .iter()
        .map(|&k| shares(site, cal, k, gauges))
        .collect();
    let s = DMatrix::from_fn(gauges.len(), members.len(), |i, j| cols[j][i]);
    let sv = s.clone().svd(false, false).singular_values;
    let (hi, lo) = (sv.max(), sv.min());
    let cond = if lo > 0.0 && hi.is_finite() {
        hi / lo
    } else {
        f64::INFINITY
    };
    (s, cond)
}

/// Every lane's weights (site lane order) for `site` under `cal`.
pub(crate) fn lane_weights(site: &Site, cal: Option<&Calibration>) -> Vec<LaneWeights> {
    (0..site.lanes.len())
        .map(|k| {
            let lane = &site.lanes[k];
            let plain = |inseparable| LaneWeights {
                channels: lane.weighing_channels.clone(),
                weights: vec![1.0; lane.weighing_channels.len()],
                inseparable,
            };
            let members = group(site, k);
            if members.len() == 1 {
                return plain(None);
            }
            let gauges = group_gauges(site, &members);
            let (s, cond) = share_matrix(site, cal, &members, &gauges);
            let others = || {
                members
                    .iter()
                    .filter(|&&j| j != k)
                    .map(|&j| site.lanes[j].id)
                    .collect::<Vec<u8>>()
            };
            if !(cond <= site.wim.transverse_condition_max) {
                return plain(Some((others(), cond)));
            }
            let Some(inv) = (s.transpose() * &s).try_inverse() else {
                return plain(Some((others(), f64::INFINITY)));
            };
            let p = inv * s.transpose();
            let row = members.iter().position(|&j| j == k).unwrap_or(0);
            let (channels, weights): (Vec<u16>, Vec<f64>) = gauges
                .iter()
                .enumerate()
                .map(|(i, c)| (*c, p[(row, i)]))
                .filter(|(_, w)| *w != 0.0)
                .unzip();
            LaneWeights {
                channels,
                weights,
                inseparable: None,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    /// The default site with lanes 1 and 2 sharing the twelve mid-span gauges.
    fn shared_site() -> Site {
        let text = crate::config::DEFAULT_SITE_TOML
            .replace(
                "role = \"weighing\"\nlane = 1",
                "role = \"weighing\"\nlanes = [1, 2]",
            )
            .replace(
                "role = \"weighing\"\nlane = 2",
                "role = \"weighing\"\nlanes = [1, 2]",
            );
        Config::from_toml(&text, "shared.toml").unwrap().site
    }

    #[test]
    fn separate_lanes_keep_their_plain_sum() {
        let site = Site::default_site();
        let w = lane_weights(&site, None);
        assert_eq!(w[0].channels, vec![1, 2, 3, 4, 5, 6]);
        assert_eq!(w[0].weights, vec![1.0; 6]);
        assert!(w.iter().all(|l| l.inseparable.is_none()));
    }

    #[test]
    fn shared_gauges_are_separated_exactly_for_loads_side_by_side() {
        // Readings built from two lane responses through the share matrix: the weights give
        // each lane's response back to round-off (P·S = I), and a lane alone reads its plain
        // group sum (Σ_c S_ck = 1).
        let site = shared_site();
        assert_eq!(site.lanes[0].weighing_channels.len(), 12);
        let w = lane_weights(&site, None);
        let gauges: Vec<u16> = w[0].channels.clone();
        let (s, cond) = share_matrix(&site, None, &[0, 1], &gauges);
        assert!(cond < site.wim.transverse_condition_max, "{cond}");
        for col in 0..2 {
            assert!((s.column(col).sum() - 1.0).abs() < 1e-12);
        }
        let (r1, r2) = (3.0e-5, -1.1e-5);
        let x: Vec<f64> = (0..gauges.len())
            .map(|i| s[(i, 0)] * r1 + s[(i, 1)] * r2)
            .collect();
        let read = |l: &LaneWeights| -> f64 {
            l.channels
                .iter()
                .zip(&l.weights)
                .map(|(c, wt)| wt * x[gauges.iter().position(|g| g == c).unwrap()])
                .sum()
        };
        assert!((read(&w[0]) - r1).abs() < 1e-12 * r1.abs());
        assert!((read(&w[1]) - r2).abs() < 1e-12 * r1.abs());
    }

    #[test]
    fn lanes_the_gauges_cannot_tell_apart_are_refused_together() {
        // A spread far wider than the deck: every gauge sees both lanes alike.
        let mut site = shared_site();
        site.wim.transverse_spread_m = 1e3;
        let w = lane_weights(&site, None);
        let (others, cond) = w[0].inseparable.clone().unwrap();
        assert_eq!(others, vec![2]);
        assert!(cond > site.wim.transverse_condition_max);
        assert_eq!(w[0].weights, vec![1.0; 12]);
    }
}
