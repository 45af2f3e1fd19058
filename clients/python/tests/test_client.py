"""The Python client against a real pipeline: the mirrors match the Rust
layout, poses come in order and tracked, frames and distance maps are
zero-copy NumPy views of the right shape and content.

Run: SKELSTREAM_BIN=target/debug/skelstream python clients/python/tests/test_client.py
"""

import gc
import itertools
import os
import signal
import subprocess
import sys

import numpy as np

import skelstream


def main() -> int:
    binary = os.environ.get("SKELSTREAM_BIN", "skelstream")
    skelstream.check_layout(binary)
    name, prefix = f"py-{os.getpid()}", f"py{os.getpid()}_"
    run = subprocess.Popen([binary, "run", "--quiet", "--pipeline", name, "--ipc-prefix", prefix,
                            "--fps", "60", "--model", "arm2"])
    client = None
    try:
        client = skelstream.connect(name, prefix)
        poses = list(itertools.islice(client.poses(timeout=60.0), 30))
        assert len(poses) == 30, f"{len(poses)} poses"
        seqs = [p.seq for p in poses]
        assert seqs == sorted(seqs) and len(set(seqs)) == 30, seqs
        assert all(p.model == "arm2" and len(p.params) == 2 for p in poses)
        tracked = sum(p.status != "lost" for p in poses)
        assert tracked >= 27, f"{tracked} of 30 tracked"
        assert all(p.end_to_end_us > 0 for p in poses)

        frame = next(client.frames(timeout=30.0))
        assert frame.array.shape == (480, 640) and frame.array.dtype == np.uint8
        values = set(np.unique(frame.array).tolist())
        assert values <= {0, 1} and 1 in values, values
        del frame

        dist = next(client.distmaps(timeout=30.0))
        assert dist.array.shape == (480, 640) and dist.array.dtype == np.float32
        a = dist.array
        assert a.min() == 0.0 and 3.0 < a.max() < 50.0, (a.min(), a.max())
        # Zero exactly on the background, positive on the figure.
        assert ((a > 0) == (a >= 1.0)).all()
        del dist
    finally:
        # The client's node goes first: the launcher, last out of the
        # test's prefix, then leaves no file of it behind.
        del client
        gc.collect()
        run.send_signal(signal.SIGTERM)
        try:
            code = run.wait(timeout=30)
        except subprocess.TimeoutExpired:
            run.kill()
            raise
    assert code == 0, f"skelstream run exited with {code}"
    print("python client: ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
