//! The handlers, one file per resource family; `super::router` wires them to paths.

pub(crate) mod alarms;
pub(crate) mod calibration;
pub(crate) mod charts;
pub(crate) mod indicators;
pub(crate) mod system;
pub(crate) mod vehicles;
