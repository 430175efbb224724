"""Shared fixtures: every ROS test runs in a private domain with discovery kept on loopback."""
from __future__ import annotations

import itertools
import os

import pytest

# Never domain 0 (other software on these machines uses it); spread by pid so parallel runs do not meet.
_DOMAINS = itertools.count(120 + (os.getpid() % 20) * 5)


def pytest_configure(config: pytest.Config) -> None:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def next_domain_id() -> int:
    domain = next(_DOMAINS)
    assert 1 <= domain <= 232, domain
    return domain


@pytest.fixture
def domain_id() -> int:
    """A fresh ROS domain id for one test."""
    return next_domain_id()


@pytest.fixture(scope="module")
def module_domain_id() -> int:
    """A fresh ROS domain id shared by the tests of one module."""
    return next_domain_id()
