"""The launcher's Prometheus endpoint, read by the Prometheus client's own
parser of the text format: summaries with quantiles, `_sum` and `_count`,
every process's counters; scrapes answered while an idle client holds a
connection open, and several at once."""

import os
import socket
import subprocess
import threading
import time
import urllib.request

from prometheus_client.parser import text_string_to_metric_families


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def scrape(port: int, timeout: float = 5.0) -> str:
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=timeout) as r:
        assert r.status == 200
        assert r.headers["Content-Type"].startswith("text/plain; version=0.0.4")
        return r.read().decode()


def test_the_metrics_endpoint_is_prometheus_text(binary):
    port = free_port()
    name, prefix = f"pyprom-{os.getpid()}", f"py{os.getpid()}7_"
    run = subprocess.Popen([binary, "run", "--quiet", "--pipeline", name, "--ipc-prefix", prefix,
                            "--fps", "60", "--model", "arm2", "--metrics-addr", f"127.0.0.1:{port}"])
    try:
        deadline = time.monotonic() + 60
        text = ""
        while "capture_to_pose" not in text or 'quantile="0.5"' not in text:
            assert time.monotonic() < deadline, f"no latencies within 60 s:\n{text}"
            time.sleep(0.3)
            try:
                text = scrape(port)
            except OSError:
                pass
        # An idle client first: the scrapes after it are not held up.
        idle = socket.create_connection(("127.0.0.1", port))
        t0 = time.monotonic()
        results, errors = [], []

        def one():
            try:
                results.append(scrape(port, timeout=3.0))
            except Exception as e:  # noqa: BLE001 (any failure is the test's)
                errors.append(e)

        threads = [threading.Thread(target=one) for _ in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert not errors and len(results) == 8, errors
        assert time.monotonic() - t0 < 3.0, "scrapes waited behind an idle client"
        idle.close()
        # A later scrape, so that the counters have moved.
        time.sleep(0.6)
        later = scrape(port)
        r = urllib.request.Request(f"http://127.0.0.1:{port}/metrics", method="POST", data=b"")
        try:
            urllib.request.urlopen(r, timeout=5)
            raise AssertionError("a POST was answered 200")
        except urllib.error.HTTPError as e:
            assert e.code == 405
    finally:
        run.terminate()
        assert run.wait(timeout=30) == 0

    families = {f.name: f for f in text_string_to_metric_families(text)}
    lat = families["skelstream_latency_seconds"]
    assert lat.type == "summary"
    series = {}
    for s in lat.samples:
        key = (s.labels["kind"], s.labels["name"])
        series.setdefault(key, {})[s.name + s.labels.get("quantile", "")] = s.value
    assert ("end_to_end", "capture_to_pose") in series
    for key, v in series.items():
        count, total = v["skelstream_latency_seconds_count"], v["skelstream_latency_seconds_sum"]
        assert count > 0 and total > 0, (key, v)
        # The mean lies between the smallest quantile and the maximum.
        q50, q100 = v["skelstream_latency_seconds0.5"], v["skelstream_latency_seconds1"]
        assert 0 < q50 <= q100 and total / count <= q100 * 1.001, (key, v)
    for kind in ("published", "processed", "dropped", "errors", "restarts", "hangs"):
        f = families[f"skelstream_{kind}"]
        assert f.type == "counter", (kind, f.type)
        assert sorted(s.labels["stage"] for s in f.samples) == sorted(
            ["source", "distmap", "skeleton", "tracker"]), kind
    published = {s.labels["stage"]: s.value for s in families["skelstream_published"].samples}
    assert published["source"] > 0 and published["tracker"] > 0
    later_published = {s.labels["stage"]: s.value
                       for s in {f.name: f for f in text_string_to_metric_families(later)}
                       ["skelstream_published"].samples}
    assert later_published["source"] > published["source"], "the counters move"
