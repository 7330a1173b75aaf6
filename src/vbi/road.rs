//! Road profiles under each lane's wheel path.
//!
//! Coordinates are along the lane's direction of travel, with x = 0 at the bridge entry (the
//! approach is at negative x). A profile is sampled on a regular grid and interpolated linearly;
//! outside its range the elevation is 0.

/// A sampled longitudinal road profile.
#[derive(Debug, Clone, PartialEq)]
pub struct RoadProfile {
    /// Position of the first sample, m (lane coordinates, bridge entry at 0).
    pub x0_m: f64,
    /// Grid spacing, m.
    pub dx_m: f64,
    /// Elevation at `x0_m + i·dx_m`, m, positive up.
    pub elevation_m: Vec<f64>,
}

impl RoadProfile {
    /// A perfectly smooth road covering `[x0_m, x0_m + length_m]`.
    pub fn smooth(x0_m: f64, length_m: f64) -> Self {
        let dx = 0.01;
        let n = (length_m / dx).ceil() as usize + 1;
        Self {
            x0_m,
            dx_m: dx,
            elevation_m: vec![0.0; n],
        }
    }

    /// Elevation at `x_m`, m (linear interpolation, 0 outside the profile).
    pub fn elevation(&self, x_m: f64) -> f64 {
        let u = (x_m - self.x0_m) / self.dx_m;
        if !(u >= 0.0) {
            return 0.0;
        }
        let i = u.floor() as usize;
        if i + 1 >= self.elevation_m.len() {
            return if i + 1 == self.elevation_m.len() {
                self.elevation_m[i]
            } else {
                0.0
            };
        }
        let f = u - i as f64;
        self.elevation_m[i] * (1.0 - f) + self.elevation_m[i + 1] * f
    }
}
