#!/usr/bin/env python3
"""/status latency while magcald collects, flushes and fits on a slow disk.

Starts the given magcald on the built-in simulator with MAGCAL_SYNC_DELAY_MS (every fsync and
fdatasync sleeps that long first: a stand-in for a slow disk), starts a session, then for
--seconds polls GET /status every 20 ms while another thread POSTs /fit every 0.5 s (each fit
stores its result: result.json, latest_result.json, session.json). Prints the latency
distribution of /status, in milliseconds.

usage: scripts/status_latency.py build/daemon/magcald [--delay-ms 200] [--seconds 10]
"""
import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request


def request(base, method, path):
    req = urllib.request.Request(base + path, method=method, data=b"" if method == "POST" else None)
    with urllib.request.urlopen(req, timeout=60) as reply:
        return reply.status, reply.read()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("magcald")
    parser.add_argument("--delay-ms", type=int, default=200)
    parser.add_argument("--seconds", type=float, default=10)
    parser.add_argument("--rate", type=int, default=500, help="simulator rate, Hz")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="magcal-latency-") as work:
        log_path = os.path.join(work, "magcald.log")
        env = dict(os.environ, MAGCAL_SYNC_DELAY_MS=str(args.delay_ms))
        with open(log_path, "w") as log:
            daemon = subprocess.Popen(
                [args.magcald, "--device", f"sim:rate={args.rate}", "--listen", "127.0.0.1:0",
                 "--state-dir", os.path.join(work, "state")], stderr=log, stdout=log, env=env)
        try:
            base = None
            deadline = time.monotonic() + 30
            while base is None and time.monotonic() < deadline:
                match = re.search(r"listening on (?:http://)?127\.0\.0\.1:(\d+)", open(log_path).read())
                if match:
                    base = f"http://127.0.0.1:{match.group(1)}"
                else:
                    time.sleep(0.05)
            if base is None:
                sys.exit("magcald did not say its port:\n" + open(log_path).read())
            while True:
                try:
                    if request(base, "GET", "/health")[0] == 200:
                        break
                except OSError:
                    time.sleep(0.05)
            request(base, "POST", "/start")
            time.sleep(1)  # some samples first, so /fit has something to fit

            done = threading.Event()
            fits = []

            def fitter():
                while not done.is_set():
                    started = time.monotonic()
                    try:
                        fits.append((request(base, "POST", "/fit")[0], time.monotonic() - started))
                    except OSError as error:
                        fits.append((str(error), time.monotonic() - started))
                    done.wait(0.5)

            thread = threading.Thread(target=fitter)
            thread.start()
            latencies = []
            end = time.monotonic() + args.seconds
            while time.monotonic() < end:
                started = time.monotonic()
                status, body = request(base, "GET", "/status")
                latencies.append((time.monotonic() - started) * 1000)
                assert status == 200, status
                time.sleep(0.02)
            done.set()
            thread.join()
            samples = json.loads(body)["session"]["samples"]
        finally:
            daemon.terminate()
            daemon.wait(10)

    latencies.sort()
    pick = lambda q: latencies[min(len(latencies) - 1, int(q * len(latencies)))]
    print(f"sync delay {args.delay_ms} ms, {args.seconds:g} s, {len(latencies)} /status requests, "
          f"{len(fits)} fits, {samples} samples")
    print(f"/status ms: p50 {pick(0.5):.1f}  p90 {pick(0.9):.1f}  p99 {pick(0.99):.1f}  "
          f"max {latencies[-1]:.1f}")


if __name__ == "__main__":
    main()
