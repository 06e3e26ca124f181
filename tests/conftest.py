import os
import signal
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("NEFSAC_SHARED", REPO.parent / "shared"))
# the authors' reference models (read, never copied): the library looks them up in $NEFSAC_REFERENCE_DIR
REFERENCE_DIR = Path(os.environ.setdefault("NEFSAC_REFERENCE_DIR", str(SHARED / "reference" / "nefsac-original")))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    d = SHARED / "data"
    if not d.exists():
        pytest.skip("../shared/data is absent")
    return d


@pytest.fixture(scope="module")
def cluster():
    """A local Ray cluster on the loopback, 2 CPUs, for the module's tests (skipped without Ray)."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture
def kill_first_worker():
    """An ``on_chunk`` callback of nefsac.distributed's engine that SIGKILLs the first Ray worker once, at the first
    finished chunk; ``.killed`` lists the pid it killed."""
    from nefsac import distributed  # noqa: PLC0415
    killed = []

    def kill_one(n):
        if not killed:
            pid = distributed.worker_pids()[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    kill_one.killed = killed
    return kill_one
