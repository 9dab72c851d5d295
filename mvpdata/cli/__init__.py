"""The `mvpdata` command (the only package that imports click): the group and its shared parts
(common), the data commands (data: build-*, collect-demos, import-rlbench, render-views, merge),
the learning commands (learn: train, eval, export), the commands that look at stores (stores:
preview, manifest), the experiment commands (experiments: run, study, report) and analyze."""

from mvpdata.cli import analyze, data, experiments, learn, stores  # noqa: F401  (each registers its commands on main)
from mvpdata.cli.common import main
from mvpdata.configs.indices import parse_indices

__all__ = ["main", "parse_indices"]
