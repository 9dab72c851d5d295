"""The `mvpdata` command (the only package that imports click): the group and its shared parts
(common), the stage commands (stages), the experiment commands (experiments: run, study,
report, analyze)."""

from mvpdata.cli import analyze, experiments, stages  # noqa: F401  (each registers its commands on main)
from mvpdata.cli.common import main, parse_indices

__all__ = ["main", "parse_indices"]
