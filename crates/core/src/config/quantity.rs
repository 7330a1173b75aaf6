//! Physical quantities in the site file: a bare number in SI units, or a string with a unit.
//!
//! Site files are written by people, and a modulus in GPa or a position in mm is easy to get
//! wrong. Every dimensioned field accepts either a plain number (taken as SI) or a string such as
//! `"35 GPa"`, `"6 m"`, `"7000 kg/m"`; a unit of the wrong dimension is a specific error that names
//! the field, the unit given and the units accepted.

use serde::{Deserialize, Serialize};
use std::fmt;

/// The dimension a field expects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dimension {
    Length,
    Pressure,
    SecondMoment,
    MassPerLength,
    Mass,
    Force,
    Speed,
    Time,
    Frequency,
    Temperature,
    Stiffness,
    RotationalStiffness,
    Damping,
    PerKelvin,
    Strain,
    Acceleration,
}

impl Dimension {
    /// Units accepted for the dimension, with their factor to SI.
    pub fn units(self) -> &'static [(&'static str, f64)] {
        match self {
            Dimension::Length => &[("m", 1.0), ("mm", 1e-3), ("cm", 1e-2), ("km", 1e3)],
            Dimension::Pressure => &[("Pa", 1.0), ("kPa", 1e3), ("MPa", 1e6), ("GPa", 1e9)],
            Dimension::SecondMoment => {
                &[("m^4", 1.0), ("m4", 1.0), ("mm^4", 1e-12), ("cm^4", 1e-8)]
            }
            Dimension::MassPerLength => &[("kg/m", 1.0), ("t/m", 1e3)],
            Dimension::Mass => &[("kg", 1.0), ("t", 1e3)],
            Dimension::Force => &[("N", 1.0), ("kN", 1e3), ("MN", 1e6)],
            Dimension::Speed => &[("m/s", 1.0), ("km/h", 1.0 / 3.6)],
            Dimension::Time => &[("s", 1.0), ("ms", 1e-3), ("min", 60.0), ("h", 3600.0)],
            Dimension::Frequency => &[("Hz", 1.0), ("kHz", 1e3)],
            Dimension::Temperature => &[("C", 1.0), ("°C", 1.0), ("degC", 1.0)],
            Dimension::Stiffness => &[("N/m", 1.0), ("kN/m", 1e3), ("MN/m", 1e6)],
            Dimension::RotationalStiffness => &[
                ("N*m/rad", 1.0),
                ("Nm/rad", 1.0),
                ("kNm/rad", 1e3),
                ("MNm/rad", 1e6),
            ],
            Dimension::Damping => &[("N*s/m", 1.0), ("Ns/m", 1.0), ("kNs/m", 1e3)],
            Dimension::PerKelvin => &[("1/C", 1.0), ("1/K", 1.0), ("%/C", 1e-2), ("%/K", 1e-2)],
            Dimension::Strain => &[("strain", 1.0), ("microstrain", 1e-6), ("ue", 1e-6)],
            Dimension::Acceleration => &[("m/s^2", 1.0), ("m/s2", 1.0), ("g", crate::model::G)],
        }
    }

    /// A short name for messages.
    pub fn name(self) -> &'static str {
        match self {
            Dimension::Length => "a length",
            Dimension::Pressure => "a pressure",
            Dimension::SecondMoment => "a second moment of area",
            Dimension::MassPerLength => "a mass per unit length",
            Dimension::Mass => "a mass",
            Dimension::Force => "a force",
            Dimension::Speed => "a speed",
            Dimension::Time => "a time",
            Dimension::Frequency => "a frequency",
            Dimension::Temperature => "a temperature",
            Dimension::Stiffness => "a stiffness",
            Dimension::RotationalStiffness => "a rotational stiffness",
            Dimension::Damping => "a damping coefficient",
            Dimension::PerKelvin => "a coefficient per degree",
            Dimension::Strain => "a strain",
            Dimension::Acceleration => "an acceleration",
        }
    }

    /// Convert `value unit` to SI, or say why not.
    pub fn to_si(self, value: f64, unit: &str) -> Result<f64, String> {
        let unit = unit.trim();
        for (name, factor) in self.units() {
            if *name == unit {
                return Ok(value * factor);
            }
        }
        let accepted: Vec<&str> = self.units().iter().map(|(n, _)| *n).collect();
        Err(format!(
            "unit '{unit}' is not {}; use one of {}",
            self.name(),
            accepted.join(", ")
        ))
    }
}

/// A number as written in the file: bare (SI) or with a unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Quantity {
    Si(f64),
    WithUnit(String),
}

impl Quantity {
    /// The value in SI units for a field of dimension `dim`.
    pub fn si(&self, dim: Dimension) -> Result<f64, String> {
        match self {
            Quantity::Si(v) => Ok(*v),
            Quantity::WithUnit(s) => {
                let s = s.trim();
                let split = s
                    .char_indices()
                    .find(|(_, c)| {
                        !(c.is_ascii_digit() || matches!(c, '.' | '-' | '+' | 'e' | 'E'))
                    })
                    .map(|(i, _)| i)
                    .unwrap_or(s.len());
                // 'e' may start a unit name only if no digit follows it; handle "5 e" poorly-formed
                let (num, unit) = s.split_at(split);
                let num = num.trim();
                let value: f64 = num
                    .parse()
                    .map_err(|_| format!("'{s}' is not a number followed by a unit"))?;
                if unit.trim().is_empty() {
                    return Ok(value);
                }
                dim.to_si(value, unit)
            }
        }
    }
}

impl From<f64> for Quantity {
    fn from(v: f64) -> Self {
        Quantity::Si(v)
    }
}

impl fmt::Display for Quantity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Quantity::Si(v) => write!(f, "{v}"),
            Quantity::WithUnit(s) => f.write_str(s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_units_to_si() {
        let q = Quantity::WithUnit("35 GPa".into());
        assert_eq!(q.si(Dimension::Pressure).unwrap(), 35e9);
        let q = Quantity::WithUnit("90 km/h".into());
        assert!((q.si(Dimension::Speed).unwrap() - 25.0).abs() < 1e-12);
        let q = Quantity::WithUnit("1.5e-3 m".into());
        assert_eq!(q.si(Dimension::Length).unwrap(), 1.5e-3);
        assert_eq!(Quantity::Si(6.0).si(Dimension::Length).unwrap(), 6.0);
    }

    #[test]
    fn wrong_dimension_names_the_unit_and_the_choices() {
        let q = Quantity::WithUnit("35 m".into());
        let e = q.si(Dimension::Pressure).unwrap_err();
        assert!(e.contains("'m'") && e.contains("GPa"), "{e}");
        let e = Quantity::WithUnit("abc Pa".into())
            .si(Dimension::Pressure)
            .unwrap_err();
        assert!(e.contains("not a number"), "{e}");
    }
}
