"""The Python client against a real pipeline: poses come in order and
tracked, frames and distance maps are zero-copy NumPy views of the right
shape and content, metrics come from every stage, and `python -m
skelstream` prints them."""

import itertools
import json
import os
import subprocess
import sys

import numpy as np

import pytest

import skelstream


def test_poses_frames_and_distance_maps(pipeline):
    name, prefix = pipeline
    client = skelstream.connect(name, prefix)
    poses = list(itertools.islice(client.poses(timeout=60.0), 30))
    assert len(poses) == 30, f"{len(poses)} poses"
    seqs = [p.seq for p in poses]
    assert seqs == sorted(seqs) and len(set(seqs)) == 30, seqs
    assert all(p.model == "arm2" and len(p.params) == 2 for p in poses)
    tracked = sum(p.status in ("tracked", "reacquired") for p in poses)
    assert tracked >= 27, f"{tracked} of 30 tracked"
    assert all(p.end_to_end_us > 0 for p in poses)
    # Pose/v2: nominal scale, a confidence for the tracked, a wall-clock
    # capture time in the last minute.
    import time
    now = time.time_ns()
    assert all(p.scale == 1.0 for p in poses)
    assert all(0.0 < p.confidence <= 1.0 for p in poses if p.status == "tracked")
    assert all(0 < now - p.capture_realtime_ns < 60e9 for p in poses), \
        [now - p.capture_realtime_ns for p in poses]
    # Head/v2: the pipeline's own frames (no injector here).
    assert all(p.origin == 0 for p in poses), [p.origin for p in poses]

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

    stages = {}
    for m in client.metrics(timeout=30.0):
        stages[m.stage] = m
        if len(stages) == 4:
            break
    assert sorted(stages) == [0, 1, 2, 3]
    assert stages[1].processed > 0 and stages[1].pid > 0
    del client


def test_python_m_skelstream_poses_and_top(pipeline):
    name, prefix = pipeline
    out = subprocess.run([sys.executable, "-m", "skelstream", "poses", "--pipeline", name,
                          "--prefix", prefix, "--count", "5", "--timeout", "60"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = [json.loads(l) for l in out.stdout.splitlines()]
    assert len(lines) == 5 and all(l["model"] == "arm2" for l in lines), out.stdout
    seqs = [l["seq"] for l in lines]
    assert seqs == sorted(seqs) and len(set(seqs)) == 5
    out = subprocess.run([sys.executable, "-m", "skelstream", "top", "--pipeline", name,
                          "--prefix", prefix, "--timeout", "60"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    rows = out.stdout.splitlines()
    assert [r.split()[0] for r in rows[1:]] == skelstream.STAGES, out.stdout


def test_python_m_skelstream_without_a_pipeline_exits_1():
    prefix = f"py{os.getpid()}0_"
    out = subprocess.run([sys.executable, "-m", "skelstream", "poses", "--pipeline", "nobody",
                          "--prefix", prefix, "--timeout", "0.5"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1, (out.returncode, out.stderr)
    assert out.stderr.count("\n") == 1 and "nobody" in out.stderr, out.stderr
    # Its node is gone: nothing of the prefix but iceoryx2's node counter,
    # which the Python client does not remove (the Rust client does).
    left = [f for f in os.listdir("/dev/shm") if f.startswith(prefix)]
    assert all(f.endswith(".global_mgmt") for f in left), left
    for f in left:
        os.unlink(os.path.join("/dev/shm", f))


@pytest.mark.pipeline_args("--appearance", "gray", "--publish-gray")
def test_gray_frames_come_beside_their_silhouettes(pipeline):
    name, prefix = pipeline
    client = skelstream.connect(name, prefix)
    gray = next(client.camera(timeout=30.0))
    assert gray.array.shape == (480, 640) and gray.array.dtype == np.uint8
    assert gray.header.format == 2, "GRAY8"
    # A camera's view: many gray levels, not a 0/1 silhouette.
    assert len(np.unique(gray.array)) > 50
    seq = gray.seq
    del gray
    frame = next(client.frames(timeout=30.0))
    assert frame.header.format == 1 and frame.seq >= seq, (frame.seq, seq)
    del frame
