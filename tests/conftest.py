import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

# Under pytest-xdist (pyproject's `-n auto`) each test process gets its share of the cores: one
# compute thread each where there are as many processes as cores, so two torch tests side by side
# do not each spin 2 threads on 2 cores. Set before anything imports torch (which reads it then);
# the commands a test starts inherit it. Results do not depend on it: every stage's bytes are the
# same for any threads and workers (tests/stages, tests/core).
if os.environ.get("PYTEST_XDIST_WORKER_COUNT"):
    _share = max(1, (os.cpu_count() or 1) // int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))
    os.environ.setdefault("OMP_NUM_THREADS", str(_share))
    os.environ.setdefault("MVPDATA_THREADS", str(_share))

from meshes import write_corpus  # noqa: E402


def pytest_collection_modifyitems(config, items):
    """The heavy tests first (stable otherwise): with the rest queued behind them, the suite's wall
    time is about its total over the processes rather than that plus the longest test."""
    items.sort(key=lambda item: item.get_closest_marker("heavy") is None)


@pytest.fixture(scope="session")
def corpus(tmp_path_factory):
    """A folder of good and broken mesh files, and uid -> expected outcome."""
    root = tmp_path_factory.mktemp("corpus")
    return root, write_corpus(root)


@pytest.fixture()
def script():
    """Import one of the scripts/*.py that remain as a module: script("compare_rvt")."""
    import importlib.util

    def load(name: str):
        path = Path(__file__).parent.parent / "scripts" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod

    return load


@pytest.fixture()
def analyze():
    """Run `mvpdata analyze NAME ARGV...` as a user does; print its output (for capsys) and raise
    SystemExit with it if the command failed."""
    from click.testing import CliRunner

    from mvpdata.cli import main

    def run(name: str, argv: list[str]) -> str:
        r = CliRunner().invoke(main, ["analyze", name, *map(str, argv)])
        print(r.output, end="")
        if r.exit_code != 0:
            raise SystemExit(r.output or repr(r.exception))
        return r.output

    return run
