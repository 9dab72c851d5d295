"""The renderer against the conventions, analytically: pixels, depth, xyz, colours, order, occlusion."""

import os

import numpy as np
import pytest
import torch

from mvpdata import contract
from mvpdata.ops.render import render_views, render_views_and_means

S = 220


def world(cube):
    return contract.cube_to_world(np.asarray(cube, dtype=np.float64)).astype(np.float32)


def expected_pixel(cube, view, s=S):
    """Column, row and depth of a cube point in a view, straight from the conventions table."""
    x, y, z = cube
    a, b, d = {"top": (x, y, 1 - z), "front": (-x, z, 1 - y), "back": (x, z, 1 + y),
               "left": (y, z, 1 - x), "right": (-y, z, 1 + x)}[view]
    return (1 + a) * s / 2 - 0.5, (1 - b) * s / 2 - 0.5, d


@pytest.mark.parametrize("backend", ["numba", "torch"])
def test_a_point_lands_where_the_conventions_say_in_every_view(backend):
    # a point exactly on a pixel centre in every view: cube coords (2i + 1)/S - 1
    cube = np.array([(2 * 150 + 1) / S - 1, (2 * 40 + 1) / S - 1, (2 * 70 + 1) / S - 1])
    out = render_views(world([cube]), np.array([[255, 128, 0]], np.uint8), backend=backend)
    assert out.shape == (5, 10, S, S) and out.dtype == torch.float32
    for v, name in enumerate(contract.VIEWS):
        col, row, depth = expected_pixel(cube, name)
        assert abs(col - round(col)) < 1e-6 and abs(row - round(row)) < 1e-6
        col, row = int(round(col)), int(round(row))
        filled = out[v, 6] > -1
        # the disc covers the centre pixel and its 4 neighbours (radius 1.32 px), nothing else
        assert filled.sum() == 5 and filled[row, col]
        assert filled[row - 1, col] and filled[row + 1, col] and filled[row, col - 1] and filled[row, col + 1]
        assert torch.allclose(out[v, :3, row, col], torch.tensor(cube, dtype=torch.float32), atol=1e-5)
        assert torch.allclose(out[v, 3:6, row, col], torch.tensor([1.0, 128 / 255, 0.0]), atol=1e-6)
        assert abs(out[v, 6, row, col].item()) < 1e-6  # one depth value: minus its own mean
        _, means, _ = render_views_and_means(world([cube]), np.array([[255, 128, 0]], np.uint8), backend=backend)
        assert abs(means[v].item() - depth) < 1e-5
        assert out[v, 7, 0, 0] == torch.linspace(-1, 1, 5)[v]
        assert torch.equal(out[v, 8, :, 0], torch.linspace(-1, 1, S)) and torch.equal(out[v, 9, 0, :], torch.linspace(-1, 1, S))
        assert torch.all(out[v, :6][:, ~filled] == 0) and torch.all(out[v, 6][~filled] == -1)


def test_which_way_is_up_in_each_view():
    # high z appears near the top rows of every side view; in the top view +x is right, +y is up
    pts = world([[0.0, 0.0, 0.8], [0.8, 0.0, 0.0], [0.0, 0.8, 0.0]])
    colours = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8)
    out = render_views(pts, colours)

    def where(v, channel):
        m = out[v, 3 + channel] > 0.99
        rows, cols = torch.nonzero(m, as_tuple=True)
        return rows.float().mean().item(), cols.float().mean().item()

    top, front, back, left, right = range(5)
    assert where(top, 1)[1] > 150 and where(top, 2)[0] < 70  # +x right, +y up
    for v in (front, back, left, right):
        assert where(v, 0)[0] < 30  # +z up
    assert where(front, 1)[1] < 70 and where(back, 1)[1] > 150  # front looks along -y: +x is on its left
    assert where(left, 2)[1] > 150 and where(right, 2)[1] < 70


def test_nearer_points_hide_farther_ones():
    # 5 red points near the top camera and a blue one below them, all on one pixel centre:
    # only the K = 5 nearest are composited, so the pixel is pure red with the red points' depth
    c = (2 * 100 + 1) / S - 1
    red = [[c, c, 0.5]] * 5
    pts = world(red + [[c, c, -0.5]])
    colours = np.array([[255, 0, 0]] * 5 + [[0, 0, 255]], np.uint8)
    out, means, _ = render_views_and_means(pts, colours)
    assert torch.allclose(out[0, 3:6, 119, 100], torch.tensor([1.0, 0.0, 0.0]))
    assert abs(out[0, 6, 119, 100].item() + means[0].item() - 0.5) < 1e-5
    # with only one red point in front, the blue one shows through the composite
    out = render_views(world([[c, c, 0.5], [c, c, -0.5]]), np.array([[255, 0, 0], [0, 0, 255]], np.uint8))
    assert torch.allclose(out[0, 3:6, 119, 100], torch.tensor([0.5, 0.0, 0.5]))


def test_points_outside_the_bounds_or_nan_are_dropped():
    c = (2 * 130 + 1) / S - 1  # on a pixel centre: its disc covers 5 pixels in each view
    pts = world([[c, c, c], [1.5, 0, 0], [0, -1.2, 0]])
    pts = np.concatenate([pts, [[np.nan, 0.0, 1.0]]]).astype(np.float32)
    out = render_views(pts, np.full((4, 3), 200, np.uint8))
    assert (out[:, 6] > -1).sum() == 5 * 5


def test_numba_and_torch_agree_on_a_batch_with_padding():
    rng = np.random.default_rng(0)
    xyz = world(rng.uniform(-0.9, 0.9, (2, 3000, 3)))
    rgb = rng.integers(0, 256, (2, 3000, 3)).astype(np.uint8)
    lengths = torch.tensor([3000, 1700])
    a = render_views(torch.from_numpy(xyz), torch.from_numpy(rgb), lengths=lengths, backend="numba")
    b = render_views(torch.from_numpy(xyz), torch.from_numpy(rgb), lengths=lengths, backend="torch")
    assert a.shape == (2, 5, 10, S, S)
    assert torch.equal(a[:, :, 6] > -1, b[:, :, 6] > -1)
    assert (a - b).abs().max() < 1e-4
    single = render_views(xyz[1, :1700], rgb[1, :1700])
    assert (single - a[1]).abs().max() < 1e-6


def test_float_colours_and_other_sizes_and_views():
    xyz = world([[0.0, 0.0, 0.0]])
    out = render_views(xyz, np.array([[0.25, 0.5, 1.0]], np.float32), image_size=224, views=("top", "front", "right"))
    assert out.shape == (3, 10, 224, 224)
    # the centre (111.5, 111.5) falls between four pixels, all within the disc
    assert (out[0, 6] > -1).sum() == 4
    for r, c in [(111, 111), (111, 112), (112, 111), (112, 112)]:
        assert torch.allclose(out[0, 3:6, r, c], torch.tensor([0.25, 0.5, 1.0]), atol=1e-6)
    assert out[2, 7, 0, 0] == 1.0  # the right view keeps its index 4 in linspace(-1, 1, 5)
    with pytest.raises(ValueError, match="unknown view"):
        render_views(xyz, np.zeros((1, 3), np.uint8), views=("top", "diagonal"))


def test_depth_mode_unprojects_pixel_centres_at_the_nearest_depth():
    c = (2 * 60 + 1) / S - 1
    xyz = world([[c + 0.004, c, 0.3]])  # off the pixel centre by less than a pixel
    out = render_views(xyz, np.full((1, 3), 255, np.uint8), xyz_mode="depth")
    assert torch.allclose(out[0, :3, 159, 60], torch.tensor([c, c, 0.3]), atol=1e-5)


def test_the_filled_mask_covers_pixels_far_nearer_than_the_mean():
    # a wide far plane and a few near points: the near pixels' channel 6 is below -1, yet filled
    rng = np.random.default_rng(0)
    far = np.column_stack([rng.uniform(-0.95, 0.95, (20000, 2)), np.full(20000, -0.95)])
    near = np.array([[0.0, 0.0, 0.95]])
    for backend in ("numba", "torch"):
        out, means, filled = render_views_and_means(world(np.concatenate([far, near])),
                                                    np.full((20001, 3), 200, np.uint8), backend=backend)
        col, row, _ = expected_pixel([0.0, 0.0, 0.95], "top")
        r, c = int(np.floor(row + 0.5)), int(np.floor(col + 0.5))
        assert filled[0, r, c] and out[0, 6, r, c] < -1
        assert torch.equal(filled, out[:, 3] > 0)  # every filled pixel has colour here


def test_output_memory_is_recycled_only_when_no_view_is_left():
    import gc

    from mvpdata.ops.render import _OutputPool

    pool = _OutputPool()
    t = pool.tensor((4, 5), torch.float32)
    view = t[1:]
    as_numpy = view.numpy()
    del t
    gc.collect()
    assert pool._idle_bytes == 0  # views still use the memory
    del view, as_numpy
    gc.collect()
    assert pool._idle_bytes == 80
    again = pool.tensor((20,), torch.float32)  # same size: the block is handed out again
    assert pool._idle_bytes == 0 and again.shape == (20,)


def test_repeated_renders_do_not_share_output_memory():
    rng = np.random.default_rng(3)
    xyz = rng.uniform(-0.3, 0.3, (2000, 3)).astype(np.float32) + contract.SCENE_CENTER.astype(np.float32)
    rgb = rng.integers(0, 256, (2000, 3), dtype=np.uint8)
    first = render_views(xyz, rgb)
    kept = first.clone()
    second = render_views(xyz[::-1].copy(), rgb)  # a live result is never overwritten by the next
    assert torch.equal(first, kept) and first.data_ptr() != second.data_ptr()


def test_stage_workers_render_on_one_thread(monkeypatch):
    """Stage workers share the cores: after worker_init, render_views runs one thread per process."""
    from mvpdata.core import parallel
    from mvpdata.ops import render

    monkeypatch.delenv("MVPDATA_THREADS", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", os.environ.get("OMP_NUM_THREADS", ""))
    threads = torch.get_num_threads()
    try:
        parallel.worker_init()
        assert render._threads() == 1 and torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(threads)
        monkeypatch.delenv("MVPDATA_THREADS", raising=False)
