#!/usr/bin/env python3
"""Dump a bridgewatch SQLite database's weighing output (vehicles, event signals as SHA-256,
rejected events, truths, indicator snapshots) as sorted text lines, every float as repr(), for a
bit-for-bit before/after comparison of a refactoring.

Usage (from the repository root, any build profile; the numbers do not depend on it):
  B=./target/debug/bridgewatch
  $B simulate --calibration 10 --seed 11 --out /tmp/calib.mcap
  $B calibrate --input /tmp/calib.mcap --out /tmp/il.json
  $B simulate --duration 30min --vehicles-per-day 40000 --seed 3 --out /tmp/rec.mcap
  $B replay /tmp/rec.mcap --calibration /tmp/il.json --db /tmp/before.db
  python3 scripts/records-dump.py /tmp/before.db > /tmp/before.txt
then the same with the changed code into a fresh database, and `cmp /tmp/before.txt /tmp/after.txt`.
"""
import sqlite3, sys, hashlib
c = sqlite3.connect(sys.argv[1])
def cols(t):
    return [r[1] for r in c.execute(f"pragma table_info({t})") if r[1] not in ('id',)]
for t, key in [('vehicles', 'time_ns, lane'), ('rejected_events', 'start_ns, lane'),
               ('truth_vehicles', 'arrival_ns, lane'), ('indicator_snapshots', 'time_ns')]:
    try:
        cs = cols(t)
    except Exception:
        continue
    for row in c.execute(f"select {', '.join(cs)} from {t} order by {key}"):
        print(t, '|'.join(repr(v) for v in row))
for row in c.execute("select v.time_ns, v.lane, e.format, e.data from event_signals e join vehicles v on v.id = e.vehicle_id order by v.time_ns, v.lane"):
    print('event_signals', row[0], row[1], row[2], hashlib.sha256(row[3]).hexdigest())
