//! placeholder: the wim room (see ARCHITECTURE.md).
