"""Test configuration: one deterministic hypothesis profile for the whole suite, and
the service in local mode (``CABLESPAN_AUTH=off``, a temporary data directory) for
every app built from the environment; tests of keys and tenants set their own."""

import atexit
import os
import shutil
import tempfile

from hypothesis import settings

_DATA_DIR = tempfile.mkdtemp(prefix="cablespan-test-data-")
atexit.register(shutil.rmtree, _DATA_DIR, ignore_errors=True)
os.environ.setdefault("CABLESPAN_AUTH", "off")
os.environ.setdefault("CABLESPAN_DATA_DIR", _DATA_DIR)

settings.register_profile("cablespan", derandomize=True, deadline=None, max_examples=60)
settings.load_profile("cablespan")
