"""Every test measures the legged references it needs anew: the store of references that
later processes on this machine read (``qdsega.tasks.legged.reference.reference_store``)
goes to a folder of the test's own."""

import pytest

from qdsega.tasks.legged.reference import REFERENCES_DIR_ENV


@pytest.fixture(autouse=True)
def _own_reference_store(tmp_path_factory, monkeypatch):
    monkeypatch.setenv(REFERENCES_DIR_ENV, str(tmp_path_factory.mktemp("references")))
