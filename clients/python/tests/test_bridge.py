"""A remote consumer in Python (eclipse-zenoh) of a pipeline's bridge:
every pose, in order, with its latency trace, decoded with the package's
mirrors. Run: SKELSTREAM_BIN=target/debug/skelstream python test_bridge.py PORT
"""

import os
import subprocess
import sys
import tempfile
import time

import zenoh

import skelstream


def main() -> int:
    binary = os.environ.get("SKELSTREAM_BIN", "skelstream")
    port = int(sys.argv[1])
    name, prefix = f"pyz-{os.getpid()}", f"pyz{os.getpid()}_"
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{port}"]')
    received = []
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(f"skelstream/{name}/pose",
                                         lambda s: received.append(bytes(s.payload.to_bytes())))
        with tempfile.TemporaryDirectory() as d:
            cfg = os.path.join(d, "pipeline.toml")
            with open(cfg, "w") as f:
                f.write(f'[bridge]\nenabled = true\nconnect = ["tcp/127.0.0.1:{port}"]\n')
            report = os.path.join(d, "report.json")
            subprocess.run([binary, "run", "--quiet", "--config", cfg, "--pipeline", name,
                            "--ipc-prefix", prefix, "--frames", "120", "--fps", "60",
                            "--model", "arm2", "--report", report], check=True, timeout=120)
            time.sleep(1.0)
            import json
            with open(report) as f:
                r = json.load(f)
        sub.undeclare()
    poses = [skelstream.decode_wire(b)[0] for b in received]
    local = r["frames"]["poses"]
    assert len(poses) == local, f"{len(poses)} poses over the bridge, {local} in the pipeline"
    seqs = [p.head.seq for p in poses]
    assert seqs == sorted(seqs), "in order"
    for p in poses:
        t = p.head.trace
        assert t.capture_ns > 0 and t.stages[3].published_ns >= t.capture_ns
    print(f"python bridge consumer: ok ({len(poses)} poses)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
