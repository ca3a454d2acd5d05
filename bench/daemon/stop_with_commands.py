#!/usr/bin/env python3
"""magcald's stop time while clients keep bridge commands in flight (a figure of daemon/README.md
"Signals and systemd"; measured, never asserted). Each run starts magcald on the simulator, lets
CLIENTS threads ask GET /device without pause, sends SIGTERM and times the exit; a command queued
for the I/O thread as the stop begins shows as a stop of the route's whole bound (4 s, a 504).

Usage: bench/daemon/stop_with_commands.py BUILD_DIR [RUNS=10] [PORT=18791] [CLIENTS=6]
"""
import http.client
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time


def wait_for_bridge(port, deadline):
    while time.monotonic() < deadline:
        try:
            connection = http.client.HTTPConnection("127.0.0.1", port, timeout=2)
            connection.request("GET", "/status")
            reply = connection.getresponse()
            body = reply.read().replace(b" ", b"")
            if reply.status == 200 and b'"bridge":{' in body:  # the connect identify came back
                return
        except OSError:
            pass
        time.sleep(0.05)
    raise SystemExit("magcald's simulator did not identify within 20 s")


def one_stop(magcald, port, clients):
    state = tempfile.mkdtemp(prefix="magcald-stop-")
    try:
        with open(f"{state}/log", "w") as log:
            daemon = subprocess.Popen([magcald, "--device", "sim", "--state-dir", f"{state}/s",
                                       "--listen", f"127.0.0.1:{port}"], stdout=log, stderr=log)
        wait_for_bridge(port, time.monotonic() + 20)
        done = threading.Event()
        statuses = {}
        lock = threading.Lock()

        def ask():
            while not done.is_set():
                try:
                    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
                    connection.request("GET", "/device")
                    reply = connection.getresponse()
                    reply.read()
                    with lock:
                        statuses[reply.status] = statuses.get(reply.status, 0) + 1
                except OSError:
                    pass

        threads = [threading.Thread(target=ask) for _ in range(clients)]
        for thread in threads:
            thread.start()
        time.sleep(0.3)  # commands in flight from every client
        signalled = time.monotonic()
        daemon.send_signal(signal.SIGTERM)
        code = daemon.wait()
        stop_s = time.monotonic() - signalled
        done.set()
        for thread in threads:
            thread.join()
        return stop_s, code, statuses
    finally:
        shutil.rmtree(state, ignore_errors=True)


def main():
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    magcald = f"{sys.argv[1]}/daemon/magcald"
    runs = int(sys.argv[2]) if len(sys.argv) > 2 else 10
    port = int(sys.argv[3]) if len(sys.argv) > 3 else 18791
    clients = int(sys.argv[4]) if len(sys.argv) > 4 else 6
    times = []
    for run in range(runs):
        stop_s, code, statuses = one_stop(magcald, port, clients)
        times.append(stop_s)
        replies = dict(sorted(statuses.items()))
        print(f"stop {run + 1}: {stop_s:.3f} s, exit {code}, replies {replies}", flush=True)
    times.sort()
    median = (times[(runs - 1) // 2] + times[runs // 2]) / 2
    print(f"{runs} stops: {times[0]:.3f}-{times[-1]:.3f} s, median {median:.3f} s, "
          f"{sum(t >= 1 for t in times)} of {runs} over 1 s")


if __name__ == "__main__":
    main()
