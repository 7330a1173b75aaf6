-- bridgewatch schema, version 5: the edge's fleet instance id (docs/fleet.md, "Two edges, one
-- site id"). A random 128-bit id (hex) made once, the first time the shipper connects, and sent
-- with every shipment: the central database refuses shipments for a site from an instance other
-- than the one that claimed it, so two edges configured with the same `site_id` are reported
-- instead of interleaving their rows and marks. It lives in the database (not the site file) so
-- that it follows the data: a restored or copied database keeps it, a new empty one gets a new
-- one.
CREATE TABLE edge_instance (
    id         INTEGER PRIMARY KEY CHECK (id = 1),
    instance   TEXT NOT NULL,
    created_ns INTEGER NOT NULL                    -- wall clock
);
