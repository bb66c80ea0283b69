//! snapcell-e2e
