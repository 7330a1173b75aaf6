//! The handlers, one file per resource family; `super::router` wires them to paths.

pub mod alarms;
pub mod calibration;
pub mod charts;
pub mod indicators;
pub mod system;
pub mod vehicles;
