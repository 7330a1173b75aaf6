#!/usr/bin/env bash
# Footprint of the daemon (issue 4): CPU share and resident memory of `bridgewatch run` on the
# default site in real time, and the speed of a replay through the daemon at full speed.
#
#   bash scripts/footprint.sh [SECONDS]     (default 120; needs a release build: cargo build --release)
#
# CPU share = (utime + stime) / wall time from /proc/PID/stat, measured after a 10 s warm-up
# (the first-start calibration run and the first vehicle are not steady state). RSS = VmHWM
# (peak resident set) from /proc/PID/status at the end.
set -euo pipefail
secs=${1:-120}
bin=target/release/bridgewatch
[ -x "$bin" ] || { echo "build first: cargo build --release" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
port=$((20000 + RANDOM % 20000))

ticks() { awk '{print $14 + $15}' "/proc/$1/stat"; }
hz=$(getconf CLK_TCK)

"$bin" run --speed realtime --db "$work/rt.db" --listen "127.0.0.1:$port" 2>"$work/rt.log" &
pid=$!
sleep 10
t0=$(ticks $pid); w0=$(date +%s.%N)
sleep "$secs"
t1=$(ticks $pid); w1=$(date +%s.%N)
rss=$(awk '/VmHWM/ {print $2}' "/proc/$pid/status")
kill -TERM $pid; wait $pid || true
cpu=$(echo "($t1 - $t0) / $hz / ($w1 - $w0) * 100" | bc -l)
printf 'real time, default site: %.2f %% of one core over %d s, peak RSS %.1f MB\n' "$cpu" "$secs" "$(echo "$rss / 1024" | bc -l)"

# Replay through the daemon: an hour of default-site traffic at full speed.
"$bin" simulate --duration 1h --seed 11 --out "$work/hour.mcap" 2>/dev/null
start=$(date +%s.%N)
"$bin" run --replay "$work/hour.mcap" --speed max --db "$work/replay.db" --listen "127.0.0.1:$((port + 1))" 2>"$work/replay.log" &
pid=$!
# The daemon keeps serving after the recording ends; stop it when the log says the source ended.
until grep -q "the source ended" "$work/replay.log"; do sleep 0.05; kill -0 $pid 2>/dev/null || break; done
end=$(date +%s.%N)
kill -TERM $pid; wait $pid || true
printf 'replay through the daemon: 3600 s of data in %.2f s = %.0f× real time (including the database)\n' \
  "$(echo "$end - $start" | bc -l)" "$(echo "3600 / ($end - $start)" | bc -l)"
