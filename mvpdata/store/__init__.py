"""Zarr v3 stores and their readers. Each writer writes whole shards; readers read only what they need."""

from mvpdata.store.points import open_points

__all__ = ["open_points", "open_views"]


def __getattr__(name):  # the views reader imports torch: load it only when asked for
    if name == "open_views":
        from mvpdata.store.views import open_views

        return open_views
    if name == "open_demos":
        from mvpdata.store.demos import open_demos

        return open_demos
    raise AttributeError(name)
