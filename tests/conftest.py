import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from meshes import write_corpus  # noqa: E402


@pytest.fixture(scope="session")
def corpus(tmp_path_factory):
    """A folder of good and broken mesh files, and uid -> expected outcome."""
    root = tmp_path_factory.mktemp("corpus")
    return root, write_corpus(root)
