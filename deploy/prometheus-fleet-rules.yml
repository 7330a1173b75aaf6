# Example Prometheus alerting rules for a bridgewatch fleet (docs/fleet.md). Scrape
# `bridgewatch fleet` (/metrics, job="bridgewatch-fleet") and, where reachable, every edge
# daemon (/metrics, job="bridgewatch"). Adapt thresholds to your bridges' traffic.
groups:
  - name: bridgewatch-fleet
    rules:
      - alert: BridgeStale
        # The bridge has not committed a shipment for longer than `--stale-after-s`.
        expr: bridgewatch_fleet_stale == 1
        for: 10m
        labels:
          severity: warning
        annotations:
          summary: "Bridge {{ $labels.site_id }} has not shipped for {{ $value | humanizeDuration }}"
          description: "No shipment from {{ $labels.site_id }} reached the central database. Its daemon keeps weighing into its local SQLite; check the link, the daemon and BRIDGEWATCH_CENTRAL_URL on the edge."

      - alert: BridgeSilentForAnHour
        expr: bridgewatch_fleet_seconds_since_ship > 3600
        labels:
          severity: critical
        annotations:
          summary: "Bridge {{ $labels.site_id }}: no shipment for over an hour"

      - alert: BridgeBacklogGrowing
        # The edge reports a backlog that has grown over 30 minutes: it ships slower than it weighs.
        expr: bridgewatch_fleet_backlog_rows > 10000 and delta(bridgewatch_fleet_backlog_rows[30m]) > 0
        for: 30m
        labels:
          severity: warning
        annotations:
          summary: "Bridge {{ $labels.site_id }}: {{ $value }} rows not yet shipped and growing"

      - alert: FleetManyBridgesStale
        # Many bridges at once: the central database or its network, not a bridge.
        expr: bridgewatch_fleet_bridges_stale > 0.2 * bridgewatch_fleet_bridges
        for: 5m
        labels:
          severity: critical
        annotations:
          summary: "{{ $value }} bridges stale at once: check the central PostgreSQL"

      - alert: BridgeSiteIdConflict
        # A second edge is shipping under this bridge's site id and is refused (docs/fleet.md,
        # "One edge per site id"): its rows pile up unshipped until its site_id is fixed.
        expr: bridgewatch_fleet_site_conflict == 1
        labels:
          severity: critical
        annotations:
          summary: "Two edges ship as {{ $labels.site_id }}: the second one is refused"
          description: "sites.conflict_instance names the refused edge. Give it its own [daemon] site_id; if it replaces the old edge, release the site: UPDATE sites SET edge_instance = NULL, marks = '{}' WHERE site_id = '{{ $labels.site_id }}'."

      - alert: BridgeOpenAlarms
        expr: bridgewatch_fleet_open_alarms > 0
        labels:
          severity: info
        annotations:
          summary: "Bridge {{ $labels.site_id }} has {{ $value }} open damage-indicator alarms"

  - name: bridgewatch-edge-shipping
    rules:
      - alert: EdgeCannotShip
        # Seen from the edge (when Prometheus can scrape it): failures and no success for 15 min.
        expr: increase(bridgewatch_ship_failures_total[15m]) > 0 and time() - bridgewatch_ship_last_success_timestamp_seconds > 900
        labels:
          severity: warning
        annotations:
          summary: "{{ $labels.instance }} cannot reach the central database"
