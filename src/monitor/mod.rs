//! placeholder: the monitor room (see ARCHITECTURE.md).
