import os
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
