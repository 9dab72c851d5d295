"""The commands that look at outputs: preview (a PNG of a store) and manifest (show, verify). Their
options are generated from their settings (mvpdata.configs.commands)."""

from __future__ import annotations

import sys

import click

from mvpdata import contract
from mvpdata.cli.common import main, reported_errors
from mvpdata.cli.options import settings_command
from mvpdata.configs import commands as C


@settings_command(main, "preview", C.Preview)
def preview(a: C.Preview) -> None:
    """Write a PNG grid of a sample's views (RGB and depth per view).

    A views store shows its stored sample; a point store renders object --index on the fly."""
    import zarr

    store, index, out, scale, episode, gif = a.store, a.index, a.out, a.scale, a.episode, a.gif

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


@settings_command(main, "browse", C.Browse)
def browse_cmd(a: C.Browse) -> None:
    """Write a static site of stores, runs, evaluations and studies: SITE/index.html and a page
    each, opened from disk in any browser, offline (docs/browse.md). An input that cannot be
    shown is named on the index and in the manifest; the others are still built."""
    from mvpdata.site.browse import browse, failed_lines

    with reported_errors():
        man = browse(list(a.paths), a.out, sample=a.sample, overwrite=a.overwrite, progress=not a.quiet)
    for line in failed_lines(man, a.out):
        click.echo(f"mvpdata: not shown: {line}", err=True)
    s = man["summary"]
    click.echo(f"{a.out}/index.html: {s['pages']} pages, {s['bytes'] / 1e6:.1f} MB")


@main.group("manifest")
def manifest_group() -> None:
    """Show or verify the manifest of a built store."""


@settings_command(manifest_group, "show", C.ManifestShow)
def manifest_show(a: C.ManifestShow) -> None:
    """Print a store's manifest readably."""
    import json

    from mvpdata.core.manifest import format_manifest, manifest_folder, read_manifest

    with reported_errors():
        man = read_manifest(a.path, items=a.json)  # the summary reads only the columns it shows
        text = json.dumps(man, indent=1) if a.json else format_manifest(man, store=manifest_folder(a.path))
    click.echo(text)


@settings_command(manifest_group, "verify", C.ManifestVerify)
def manifest_verify(a: C.ManifestVerify) -> None:
    """Recompute every output hash of each store (paths or quoted globs, e.g. 'data/views-*.zarr');
    name what differs and exit 1 if anything does. A block whose files are unchanged since the
    last clean check (its stamp beside the store) is not read again unless --full.

    With --against, the store must also reproduce a reference manifest's outputs byte for byte."""
    from mvpdata.core.manifest import read_manifest
    from mvpdata.core.verify import compare_outputs, verify
    from mvpdata.store.common import expand_stores

    paths, against = a.paths, a.against
    failed = False
    with reported_errors():
        stores = expand_stores(list(paths), "store")
        if against and len(stores) > 1:
            raise ValueError("--against compares one store; give one path")
        from mvpdata.core import location as loc

        for path in stores:
            if not loc.exists(path):
                raise FileNotFoundError(f"{path}: no such store")
            problems = verify(path, progress=True, reuse=not a.full, record=True)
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


