"""Fixtures of the Python client's tests: the `skelstream` binary
(``SKELSTREAM_BIN``, else the one on PATH) and a running pipeline with a
name and resource prefix of its own, stopped (SIGTERM, exit 0) after the
test."""

import gc
import os
import signal
import subprocess

import pytest


@pytest.fixture(scope="session")
def binary() -> str:
    return os.environ.get("SKELSTREAM_BIN", "skelstream")


@pytest.fixture
def pipeline(binary, request):
    tag = f"{request.node.name[:12]}-{os.getpid()}"
    name, prefix = f"py-{tag}", f"py{os.getpid()}{len(request.node.name)}_"
    extra = request.node.get_closest_marker("pipeline_args")
    run = subprocess.Popen([binary, "run", "--quiet", "--pipeline", name, "--ipc-prefix", prefix,
                            "--fps", "60", "--model", "arm2", *(extra.args if extra else ())])
    try:
        yield name, prefix
    finally:
        # The test's clients go first: the launcher, last out of the
        # prefix, then leaves no file of it behind.
        gc.collect()
        run.send_signal(signal.SIGTERM)
        try:
            code = run.wait(timeout=30)
        except subprocess.TimeoutExpired:
            run.kill()
            raise
        assert code == 0, f"skelstream run exited with {code}"
