//! The fleet: many bridges, one central PostgreSQL, one view over all of them (docs/fleet.md).
//!
//! One daemon per bridge stays the rule, with its embedded SQLite as the durable buffer; a road
//! authority's hundreds of bridges need one place that lists them all and survives any one
//! link going down. That place is an existing engine, PostgreSQL, not a home-made server:
//! - `ship`: the edge task of `bridgewatch run` that copies the bridge's rows to the central
//!   database, at least once, idempotent, in order, resuming from its marks;
//! - `central`: the central schema (`migrations/postgres/`), the shipment transaction and the
//!   reads;
//! - `api`: `bridgewatch fleet`, the HTTP API and overview page over the central database, with
//!   the fleet's Prometheus metrics.

pub mod api;
pub(crate) mod central;
pub mod ship;

pub use central::{Central, EdgeStatus, ShipCounts, Shipment, indicator_states};
pub use ship::ShipConfig;

/// Errors of the fleet room.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    #[error(
        "[daemon] central_url_env names the environment variable {0}, which is not set (or empty): export the central PostgreSQL connection string in it"
    )]
    MissingUrl(String),
    #[error("invalid central database URL: {0}")]
    BadUrl(String),
    #[error("central database: {0}")]
    Postgres(#[from] sqlx::Error),
    #[error("central schema migration failed: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("local database: {0}")]
    Store(#[from] crate::store::StoreError),
    #[error("JSON encoding failed: {0}")]
    Json(#[from] serde_json::Error),
    #[error("inconsistent shipment: {0}")]
    Inconsistent(String),
    #[error(
        "site id {site_id:?} is shipped by another edge (instance {owner}); this edge is instance {instance}, so its shipment was refused: give every bridge its own [daemon] site_id, or, if this edge replaces that one, release the site in the central database: UPDATE sites SET edge_instance = NULL, marks = '{{}}' WHERE site_id = '{site_id}'"
    )]
    SiteConflict {
        site_id: String,
        owner: String,
        instance: String,
    },
}
