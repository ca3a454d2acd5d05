#!/usr/bin/env python3
"""/status latency and daemon RSS while clients download a multi-million-sample session.

Makes a session with the given magcald on the built-in simulator, stops it, grows its
samples.csv to --samples lines (copies of its own lines), restarts magcald on that state dir so
the big session is the latest, then opens --clients concurrent GET /samples downloads: "never"
clients send the request and never read (4 KiB receive buffer), "read" clients read as fast as
they can and start over when done. Meanwhile GET /status is polled every 20 ms for --seconds and
the daemon's VmRSS is sampled every 50 ms. Prints the /status latency distribution (ms), how
many polls got no answer within --timeout, and RSS before and at most during the downloads.

usage: scripts/bulk_latency.py build/daemon/magcald [--samples 4300000] [--clients 8]
                              [--mode never|read] [--seconds 10]
"""
import argparse
import glob
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request


def request(base, method, path, timeout=60):
    req = urllib.request.Request(base + path, method=method, data=b"" if method == "POST" else None)
    with urllib.request.urlopen(req, timeout=timeout) as reply:
        return reply.status, reply.read()


def start_daemon(magcald, state, log_path):
    log = open(log_path, "w")
    daemon = subprocess.Popen([magcald, "--device", "sim:rate=500", "--listen", "127.0.0.1:0",
                               "--state-dir", state], stderr=log, stdout=log)
    deadline = time.monotonic() + 300  # reloading millions of samples takes a while
    base = None
    while time.monotonic() < deadline:
        match = re.search(r"listening on (?:http://)?127\.0\.0\.1:(\d+)", open(log_path).read())
        if match:
            base = f"http://127.0.0.1:{match.group(1)}"
            try:
                if request(base, "GET", "/health", timeout=5)[0] == 200:
                    return daemon, base
            except OSError:
                pass
        if daemon.poll() is not None:
            break
        time.sleep(0.05)
    daemon.kill()
    sys.exit("magcald did not come up:\n" + open(log_path).read())


def rss_kib(pid):
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return -1


def percentile(values, p):
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(p * (len(ordered) - 1) + 0.5))]


def download(port, mode, stop):
    request_bytes = f"GET /samples HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n\r\n"
    while not stop.is_set():
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        if mode == "never":
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        try:
            sock.connect(("127.0.0.1", port))
            sock.sendall(request_bytes.encode())
            if mode == "never":
                stop.wait()
            else:
                sock.settimeout(1.0)
                while not stop.is_set():
                    try:
                        if not sock.recv(1 << 16):
                            break
                    except socket.timeout:
                        continue
        except OSError:
            time.sleep(0.05)
        finally:
            sock.close()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("magcald")
    parser.add_argument("--samples", type=int, default=4_300_000)
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--mode", choices=["never", "read"], default="never")
    parser.add_argument("--seconds", type=float, default=10)
    parser.add_argument("--timeout", type=float, default=30, help="one /status poll, seconds")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="magcal-bulk-") as work:
        state = os.path.join(work, "state")
        daemon, base = start_daemon(args.magcald, state, os.path.join(work, "first.log"))
        request(base, "POST", "/start")
        time.sleep(1.0)
        request(base, "POST", "/stop")
        daemon.send_signal(signal.SIGTERM)
        daemon.wait(timeout=30)
        (samples_csv,) = glob.glob(os.path.join(state, "sessions", "*", "samples.csv"))
        with open(samples_csv) as f:
            lines = f.read().splitlines()[1:]
        with open(samples_csv, "a") as f:
            block = "\n".join(lines) + "\n"
            have = len(lines)
            while have + len(lines) <= args.samples:
                f.write(block)
                have += len(lines)
            f.write("\n".join(lines[: args.samples - have]) + ("\n" if args.samples > have else ""))

        daemon, base = start_daemon(args.magcald, state, os.path.join(work, "second.log"))
        try:
            port = int(base.rsplit(":", 1)[1])
            held = request(base, "GET", "/status")[1]
            match = re.search(rb'"samples":\s*(\d+)', held)
            print(f"session samples: {match.group(1).decode() if match else '?'}")
            rss_before = rss_kib(daemon.pid)
            stop = threading.Event()
            clients = [threading.Thread(target=download, args=(port, args.mode, stop))
                       for _ in range(args.clients)]
            for c in clients:
                c.start()
            rss_max = rss_before
            rss_done = threading.Event()

            def watch_rss():
                nonlocal rss_max
                while not rss_done.is_set():
                    rss_max = max(rss_max, rss_kib(daemon.pid))
                    time.sleep(0.05)

            watcher = threading.Thread(target=watch_rss)
            watcher.start()
            time.sleep(0.5)  # the downloads are under way
            latencies = []
            unanswered = 0
            until = time.monotonic() + args.seconds
            while time.monotonic() < until:
                asked = time.monotonic()
                try:
                    request(base, "GET", "/status", timeout=args.timeout)
                    latencies.append((time.monotonic() - asked) * 1000)
                except OSError:
                    unanswered += 1
                time.sleep(0.02)
            stop.set()
            for c in clients:
                c.join()
            rss_done.set()
            watcher.join()
            print(f"{args.clients} '{args.mode}' downloads of /samples, /status polled "
                  f"{len(latencies)} times, {unanswered} unanswered within {args.timeout:.0f} s")
            if latencies:
                print(f"/status ms: p50 {percentile(latencies, 0.5):.2f}  "
                      f"p99 {percentile(latencies, 0.99):.2f}  max {max(latencies):.2f}")
            print(f"daemon RSS: {rss_before / 1024:.1f} MiB before, "
                  f"{rss_max / 1024:.1f} MiB at most during")
        finally:
            asked = time.monotonic()
            daemon.send_signal(signal.SIGTERM)
            try:
                daemon.wait(timeout=60)
                print(f"SIGTERM after the downloads: exited in {time.monotonic() - asked:.2f} s")
            except subprocess.TimeoutExpired:
                daemon.kill()
                daemon.wait()
                print("SIGTERM after the downloads: still running after 60 s, killed")


if __name__ == "__main__":
    main()
