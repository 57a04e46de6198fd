"""Fixtures of the deploy tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.deploy.site_support import Tls, make_tls


@pytest.fixture
def tls(tmp_path: Path) -> Tls:
    """A site's TLS material (make-certs.sh) in a temporary directory and a free port."""
    return make_tls(tmp_path)
