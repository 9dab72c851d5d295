"""The commands that look at outputs: preview (a PNG of a store) and manifest (show, verify)."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from mvpdata import contract
from mvpdata.cli.common import defaults, main, reported_errors
from mvpdata.config import (DemoParams, ExportParams, ImportParams, MaeConfig,
                            MaeParams, PointParams, PolicyParams, TrainConfig, ViewParams)

#: the defaults every option below shows and passes on: read from the settings, never restated
_TC, _MAE, _MP, _PP = (defaults(c) for c in (TrainConfig, MaeConfig, MaeParams, PolicyParams))
_PT, _VP, _DP, _IP, _EP = (defaults(c) for c in (PointParams, ViewParams, DemoParams, ImportParams, ExportParams))



@main.command("preview")
@click.argument("store", type=click.Path(exists=True, path_type=Path))
@click.option("--index", default=0, show_default=True, type=click.IntRange(min=0), help="Sample (views store) or object (point store) index.")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="PNG file to write.")
@click.option("--episode", default=None, type=int, help="Demos store: the episode to show (cameras at each keyframe).")
@click.option("--scale", default=1, show_default=True, help="Enlarge each pixel this many times.")
@click.option("--gif", "gif", default=None, type=click.Path(path_type=Path),
              help="Demos store: also write an animated GIF of the episode's camera frames here.")
def preview(store, index, out, scale, episode, gif):
    """Write a PNG grid of a sample's views (RGB and depth per view).

    A views store shows its stored sample; a point store renders object --index on the fly."""
    import zarr


    with reported_errors(IndexError):
        from mvpdata.core.outputs import check_output_path

        for target in (out, gif):
            if target is not None:
                check_output_path(target, [store])
        kind = zarr.open_group(str(store), mode="r").attrs.get("schema")
        from mvpdata.analyze.preview import save_views_png

        if kind == contract.VIEWS_SCHEMA:
            from mvpdata.store import open_views

            ds = open_views(store)
            item = ds[index]
            save_views_png(item["views"], ds.views, out, title=f"{item['uid']} (render {item['render']})", scale=scale)
        elif kind == contract.DEMOS_SCHEMA:
            from mvpdata.analyze.preview import save_episode_png

            save_episode_png(store, index if episode is None else episode, out)
            if gif is not None:
                from mvpdata.analyze.preview import save_episode_gif

                save_episode_gif(store, index if episode is None else episode, gif)
        elif kind == contract.POINTS_SCHEMA:
            from mvpdata.ops.render import render_views
            from mvpdata.store import open_points

            uid, xyz, rgb = open_points(store)[index]
            save_views_png(render_views(xyz, rgb), contract.VIEWS, out, title=uid, scale=scale)
        else:
            raise ValueError(f"{store}: not a views or point store (schema {kind!r})")
    click.echo(f"wrote {out}")


@main.group("manifest")
def manifest_group() -> None:
    """Show or verify the manifest of a built store."""


@manifest_group.command("show")
@click.argument("path")
@click.option("--json", "as_json", is_flag=True, help="Print the raw JSON.")
def manifest_show(path, as_json):
    """Print a store's manifest readably."""
    import json

    from mvpdata.core.manifest import format_manifest, read_manifest

    with reported_errors():
        man = read_manifest(path)
    click.echo(json.dumps(man, indent=1) if as_json else format_manifest(man))


@manifest_group.command("verify")
@click.argument("paths", nargs=-1, required=True)
@click.option("--against", type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Also require the outputs to equal those of this (committed) manifest, e.g. manifests/*.json.")
def manifest_verify(paths, against):
    """Recompute every output hash of each store (paths or quoted globs, e.g. 'data/views-*.zarr');
    name what differs and exit 1 if anything does.

    With --against, the store must also reproduce a reference manifest's outputs byte for byte."""
    from mvpdata.core.manifest import compare_outputs, read_manifest, verify
    from mvpdata.store.common import expand_stores

    failed = False
    with reported_errors():
        stores = expand_stores(list(paths), "store")
        if against and len(stores) > 1:
            raise ValueError("--against compares one store; give one path")
        from mvpdata.store import location as loc

        for path in stores:
            if not loc.exists(path):
                raise FileNotFoundError(f"{path}: no such store")
            problems = verify(path, progress=True)
            if against:
                problems += [f"against {against}: {p}" for p in compare_outputs(read_manifest(path), read_manifest(against))]
            for p in problems:
                click.echo(f"{path}: {p}", err=True)
            if problems:
                failed = True
            else:
                click.echo(f"{path}: ok, every output matches its manifest")
    if failed:
        sys.exit(1)


