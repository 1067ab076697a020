import importlib
import os
import sys
from pathlib import Path

# Headless rendering everywhere in the test suite.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pytest
import torch as th


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    # The suite runs one pytest worker per core: a second torch thread per worker only oversubscribes them.
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.fixture(scope="session")
def import_script():
    """Imports a module of ``scripts/`` by name (the scripts are files, not a package)."""
    scripts = str(Path(__file__).resolve().parent.parent / "scripts")

    def load(name):
        sys.path.insert(0, scripts)
        try:
            return importlib.import_module(name)
        finally:
            sys.path.remove(scripts)

    return load
