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
