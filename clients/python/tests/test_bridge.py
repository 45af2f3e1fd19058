"""A remote consumer in Python (eclipse-zenoh, the `bridge` extra) of a
pipeline's bridge: every pose, in order, with its latency trace, decoded
with the package's mirrors."""

import json
import os
import socket
import subprocess
import time

import zenoh

import skelstream


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_zenoh_consumer_gets_every_pose_of_the_bridge(binary, tmp_path):
    port = free_port()
    name, prefix = f"pyz-{os.getpid()}", f"pyz{os.getpid()}_"
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{port}"]')
    received = []
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(f"skelstream/{name}/pose",
                                         lambda s: received.append(bytes(s.payload.to_bytes())))
        cfg = tmp_path / "pipeline.toml"
        cfg.write_text(f'[bridge]\nenabled = true\nconnect = ["tcp/127.0.0.1:{port}"]\n')
        report = tmp_path / "report.json"
        subprocess.run([binary, "run", "--quiet", "--config", str(cfg), "--pipeline", name,
                        "--ipc-prefix", prefix, "--frames", "120", "--fps", "60",
                        "--model", "arm2", "--report", str(report)], check=True, timeout=120)
        time.sleep(1.0)
        r = json.loads(report.read_text())
        sub.undeclare()
    poses = [skelstream.decode_wire(b)[0] for b in received]
    local = r["frames"]["poses"]
    assert local > 0
    assert len(poses) == local, f"{len(poses)} poses over the bridge, {local} in the pipeline"
    seqs = [p.head.seq for p in poses]
    assert seqs == sorted(seqs), "in order"
    for p in poses:
        t = p.head.trace
        assert t.capture_ns > 0 and t.stages[3].published_ns >= t.capture_ns
