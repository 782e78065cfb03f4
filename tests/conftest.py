"""Shared fixtures. Tests on ../shared data fail under CI=true when it is absent (CI always has
it) and skip elsewhere, saying why."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("PBD_BT_SHARED", REPO.parent / "shared"))
KIT_TAKES = SHARED / "data" / "kit_bimacs_zed" / "subject_2" / "task_1_k_cooking"
KIT_TRUTH = SHARED / "data" / "kit_bimacs_zed" / "ground_truth" / "subject_2" / "task_1_k_cooking"


def require_shared(path: Path) -> Path:
    """Return ``path`` if it exists; fail under CI, skip otherwise."""
    if path.exists():
        return path
    msg = f"development data {path} is missing (../shared beside the checkout)"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(msg + " - CI must have it")
    pytest.skip(msg)


@pytest.fixture(scope="session")
def kit_takes() -> Path:
    return require_shared(KIT_TAKES)


@pytest.fixture(scope="session")
def kit_truth() -> Path:
    return require_shared(KIT_TRUTH)


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    return require_shared(SHARED)


@pytest.fixture(scope="session")
def ontology():
    from pbd_bt.knowledge.ontology import Ontology
    return Ontology.load()
