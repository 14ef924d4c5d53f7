"""Reads scans from a SCIP 2.0 sensor at HOST:PORT with hokuyolx, and prints them as JSON lines:
the sensor's raw time stamp and the readings (mm). Run by agent/tests/hokuyo_peer.rs."""
import json
import sys

from hokuyolx import HokuyoLX

host, port, count = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
laser = HokuyoLX(addr=(host, port), convert_time=False, timeout=5)
print(json.dumps({"model": laser.model, "amin": laser.amin, "amax": laser.amax,
                  "aforw": laser.aforw, "ares": laser.ares, "scan_freq": laser.scan_freq}),
      flush=True)
# A single scan on demand (GD), then a continuous stream (MD).
ts, scan = laser.get_dist()
print(json.dumps({"kind": "GD", "timestamp": int(ts), "ranges": [int(r) for r in scan]}), flush=True)
for scan, ts, pending in laser.iter_dist(scans=count):
    print(json.dumps({"kind": "MD", "timestamp": int(ts), "ranges": [int(r) for r in scan]}),
          flush=True)
laser.close()
