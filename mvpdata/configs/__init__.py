"""Every setting of every command, in one place: frozen dataclasses whose fields carry their
defaults, help texts and ranges, importing nothing heavier than the contract. The command line is
generated from them (mvpdata.cli.options) and pipeline files are checked against them.

- train: TrainConfig, RVT_RECIPE, MaeConfig, MaeParams, PolicyParams;
- stages: PointParams, ViewParams, DemoParams, ImportParams, ExportParams.
"""
