"""Frames: PNG and SVG bytes, their geometry, their determinism."""

from __future__ import annotations

import io
import os
import pickle
import re
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from ccm_cli.layout import CLUSTER, FREE, INTERIOR, RIGID, PartLayout
from ccm_cli.render import STYLE, FrameRenderer, encode_png, view_box

SVG_NS = {"svg": "http://www.w3.org/2000/svg"}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
NO_BONES = np.zeros((0, 2, 2))


def rgb255(colour: str) -> tuple[int, int, int]:
    return tuple(int(round(c * 255)) for c in to_rgb(colour))


def decode(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def square_rig(*, triangles: bool = False):
    """One square part [-1, 1]^2, corners rigid, edge midpoints free / cluster.

    With ``triangles`` it also has a centre interior vertex and a fan of four
    triangles, the second one given clockwise.
    """
    outline = np.array(
        [[-1, -1], [0, -1], [1, -1], [1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0]], dtype=float
    )
    kinds = np.array([RIGID, FREE, RIGID, CLUSTER, RIGID, FREE, RIGID, CLUSTER])
    if not triangles:
        return [PartLayout("square", 0, 8)], kinds, outline
    tris = np.array([[0, 2, 8], [4, 2, 8], [4, 6, 8], [6, 0, 8]])
    vertices = np.vstack([outline, [[0, 0]]])
    return [PartLayout("square", 0, 8, 1, tris)], np.append(kinds, INTERIOR), vertices


BONES = np.array([[[-0.5, 0.0], [0.5, 0.0]]])


def renderer(view=(-2.0, -2.0, 2.0, 2.0), size=64, title="ccm_tension-0.5", **kw):
    parts, kinds, _ = square_rig(**kw)
    return FrameRenderer(parts, kinds, view, size=size, title=title)


def svg_numbers(d: str) -> np.ndarray:
    return np.array([float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", d)]).reshape(-1, 2)


# -- view box


def test_view_box_pads_by_margin_of_larger_side_over_all_frames():
    mins = np.array([[0.0, 0.0], [-1.0, 2.0]])  # per frame
    maxs = np.array([[10.0, 4.0], [8.0, 5.0]])
    assert view_box(mins, maxs, margin=0.1) == pytest.approx((-2.1, -1.1, 11.1, 6.1))


@pytest.mark.parametrize(
    ("lo", "hi"), [((3.0, 3.0), (3.0, 3.0)), ((0.0, 5.0), (10.0, 5.0)), ((1e6, 0), (1e6, 0))]
)
def test_view_box_is_never_zero_size(lo, hi):
    for margin in (0.05, 0.0):
        xmin, ymin, xmax, ymax = view_box(np.array(lo), np.array(hi), margin=margin)
        assert xmax > xmin and ymax > ymin
        assert xmin <= lo[0] <= hi[0] <= xmax and ymin <= lo[1] <= hi[1] <= ymax


# -- PNG


def test_png_signature_and_size_follow_the_view_aspect():
    wide = renderer(view=(0.0, 0.0, 200.0, 100.0), size=80)
    tall = renderer(view=(0.0, 0.0, 100.0, 300.0), size=90)
    _, _, vertices = square_rig()
    for r, shape in [(wide, (40, 80, 3)), (tall, (90, 30, 3))]:
        png = r.png(vertices, BONES, frame=3)
        assert png.startswith(PNG_SIGNATURE)
        assert decode(png).shape == shape
        assert (r.width, r.height) == (shape[1], shape[0])


def test_png_is_byte_identical_on_rerender_fresh_renderer_and_pickle():
    _, _, vertices = square_rig()
    r = renderer()
    first = r.png(vertices, BONES, frame=1)
    other = r.png(vertices * 0.5, BONES, frame=2)  # a different frame in between
    assert r.png(vertices, BONES, frame=1) == first
    assert renderer().png(vertices, BONES, frame=1) == first
    assert pickle.loads(pickle.dumps(r)).png(vertices, BONES, frame=1) == first
    assert other != first
    assert b"Software" not in first and b"tEXt" not in first and b"tIME" not in first


def test_png_ignores_the_users_matplotlibrc_in_another_process(tmp_path):
    (tmp_path / "matplotlibrc").write_text(
        "lines.linewidth: 9\npatch.antialiased: False\nfont.size: 40\n"
        "figure.facecolor: red\npath.simplify_threshold: 1.0\ntext.hinting: none\n"
        "agg.path.chunksize: 3\n"
    )
    _, _, vertices = square_rig()
    r = renderer(size=96)
    job = pickle.dumps((r, vertices, BONES))
    child = (
        "import pickle, sys\n"
        "r, v, b = pickle.loads(sys.stdin.buffer.read())\n"
        "sys.stdout.buffer.write(pickle.dumps((r.png(v, b, frame=4), r.svg(v, b, frame=4))))\n"
    )
    env = {**os.environ, "MATPLOTLIBRC": str(tmp_path), "MPLCONFIGDIR": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-c", child], input=job, capture_output=True, env=env, check=True
    ).stdout
    png, svg = pickle.loads(out)
    assert png == r.png(vertices, BONES, frame=4)
    assert svg == r.svg(vertices, BONES, frame=4)


@pytest.mark.parametrize("triangles", [False, True])
def test_png_fills_the_part_and_leaves_the_background(triangles):
    parts, kinds, vertices = square_rig(triangles=triangles)
    r = FrameRenderer(parts, kinds, (-2.0, -2.0, 2.0, 2.0), size=64)
    image = decode(r.png(vertices, NO_BONES))
    fill, background = rgb255(STYLE.fills[0]), rgb255(STYLE.background)
    # the square spans pixels 16..48 (16 px per unit); rig (0.7, 0.2) is pixel
    # (column 43, row 28), inside the triangle [4, 2, 8] that was given clockwise
    assert tuple(image[28, 43]) == fill
    assert tuple(image[44, 22]) == fill  # rig (-0.6, -0.75), the bottom triangle
    assert tuple(image[4, 4]) == background
    assert tuple(image[60, 32]) == background
    # the outline is stroked in its colour at the square's edge (x = 16 px)
    dark = image[32, 14:19].sum(axis=1).min()
    assert dark < sum(fill) - 150


def test_png_shows_a_changed_vertex():
    _, _, vertices = square_rig()
    r = renderer()
    moved = vertices.copy()
    moved[1] = [0.0, -1.6]  # a free vertex pulled out
    before, after = decode(r.png(vertices, BONES)), decode(r.png(moved, BONES))
    changed = np.argwhere((before != after).any(axis=2))
    assert len(changed) > 0
    rows = changed[:, 0]
    assert rows.max() > 48  # below the square's bottom edge (y = -1 is row 48)


def test_encode_png_round_trips_pixels():
    rgb = np.random.default_rng(0).integers(0, 256, (7, 5, 3), dtype=np.uint8)
    assert np.array_equal(decode(encode_png(rgb)), rgb)


# -- SVG


def test_svg_outline_maps_back_to_the_vertices_through_the_view_box():
    parts, kinds, vertices = square_rig()
    view = (-2.0, -3.0, 6.0, 5.0)
    r = FrameRenderer(parts, kinds, view, size=200, title="a <b> & c")
    root = ET.fromstring(r.svg(vertices, BONES, frame=12))
    assert (root.get("width"), root.get("height"), root.get("viewBox")) == (
        "200",
        "200",
        "0 0 200 200",
    )
    (outline,) = root.findall("svg:g[@class='outline']/svg:path", SVG_NS)
    assert outline.get("data-part") == "square"
    px = svg_numbers(outline.get("d"))
    scale = 200 / 8
    back = np.column_stack([px[:, 0] / scale + view[0], view[3] - px[:, 1] / scale])
    np.testing.assert_allclose(back, vertices, atol=1e-3 / scale)
    (line,) = root.findall("svg:g[@class='bones']/svg:line", SVG_NS)
    x1, y1, x2, y2 = (float(line.get(k)) for k in ("x1", "y1", "x2", "y2"))
    assert (x1, y1, x2, y2) == pytest.approx((37.5, 125.0, 62.5, 125.0))
    # cluster squares and free circles, one per vertex of that kind
    assert len(root.findall("svg:g[@class='cluster']/svg:rect", SVG_NS)) == 2
    assert len(root.findall("svg:g[@class='free']/svg:circle", SVG_NS)) == 2
    assert len(root.findall("svg:g[@class='rigid']/svg:circle", SVG_NS)) == 4
    (text,) = root.findall("svg:text", SVG_NS)
    assert text.text == "a <b> & c, frame 12"


def test_svg_of_a_wide_image_keeps_one_scale_and_centres_the_view():
    parts, kinds, vertices = square_rig()
    r = FrameRenderer(parts, kinds, (-1.0, -1.0, 1.0, 1.0), size=100)
    # a 2 x 2 view at 100 px: 50 px per unit in both directions
    assert (r.width, r.height) == (100, 100)
    r = FrameRenderer(parts, kinds, (-1.0, -1.0, 3.0, 1.01), size=100)
    assert (r.width, r.height) == (100, 50)
    px = r.to_pixels(vertices)
    sides = px.max(axis=0) - px.min(axis=0)
    assert sides[0] == pytest.approx(sides[1])  # the square stays square
    # the view's centre is the image's centre
    assert r.to_pixels(np.array([1.0, 0.005])) == pytest.approx([50.0, 25.0])


def test_svg_of_triangles_fills_every_triangle_once():
    parts, kinds, vertices = square_rig(triangles=True)
    r = FrameRenderer(parts, kinds, (-2.0, -2.0, 2.0, 2.0), size=64)
    root = ET.fromstring(r.svg(vertices, NO_BONES))
    (fill,) = root.findall("svg:g[@class='fill']/svg:path", SVG_NS)
    subpaths = [s for s in fill.get("d").split("M") if s]
    assert len(subpaths) == 4
    for sub in subpaths:
        tri = svg_numbers(sub)
        assert tri.shape == (3, 2)
        # counter-clockwise in rig coordinates is clockwise in y-down pixels
        a, b, c = tri
        assert (b - a)[0] * (c - a)[1] - (b - a)[1] * (c - a)[0] < 0
    # interior vertices are not marked
    assert len(root.findall(".//svg:circle", SVG_NS)) == 4 + 2


def test_svg_is_deterministic_and_shows_a_changed_vertex():
    _, _, vertices = square_rig()
    r = renderer()
    svg = r.svg(vertices, BONES, frame=0)
    assert r.svg(vertices, BONES, frame=0) == svg == renderer().svg(vertices, BONES, frame=0)
    moved = vertices.copy()
    moved[3, 0] += 0.01
    assert r.svg(moved, BONES, frame=0) != svg


def test_degenerate_view_box_renders():
    parts, kinds, vertices = square_rig()
    collapsed = np.zeros_like(vertices) + [5.0, -2.0]
    view = view_box(collapsed.min(axis=0), collapsed.max(axis=0))
    r = FrameRenderer(parts, kinds, view, size=32, title="x")
    assert decode(r.png(collapsed, BONES * 0 + [5.0, -2.0])).shape == (32, 32, 3)
    ET.fromstring(r.svg(collapsed, NO_BONES))
    # even a zero-size view given directly
    r = FrameRenderer(parts, kinds, (5.0, -2.0, 5.0, -2.0), size=32)
    assert decode(r.png(collapsed, NO_BONES)).shape == (32, 32, 3)


# -- PNG drawing shortcuts: the pixels matplotlib's own drawing gives


def wobbly_rig(n: int = 60, *, triangles: bool = False):
    """A ring of ``n`` vertices at irregular radii and every role, bones across it."""
    angle = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    radius = 1.0 + 0.3 * np.sin(5 * angle) + 0.05 * np.cos(17 * angle)
    outline = np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    kinds = np.array([(RIGID, RIGID, FREE, CLUSTER, FREE)[i % 5] for i in range(n)])
    bones = np.array([[[-0.9, -0.1], [0.0, 0.05]], [[0.0, 0.05], [0.8, 0.3]]])
    if not triangles:
        return [PartLayout("ring", 0, n)], kinds, outline, bones
    tris = np.array([[i, (i + 1) % n, n] for i in range(n)])
    vertices = np.vstack([outline, [[0.05, -0.02]]])
    return [PartLayout("ring", 0, n, 1, tris)], np.append(kinds, INTERIOR), vertices, bones


def figure_pixels(r: FrameRenderer, vertices, bones, frame) -> np.ndarray:
    """The frame as a matplotlib figure draws it: the same artists plus a
    `Text` in one figure, `FigureCanvasAgg.draw` under `agg._RC`."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.font_manager import FontProperties
    from matplotlib.text import Text
    from matplotlib.transforms import IdentityTransform

    from ccm_cli import agg, render

    st = r.style
    with matplotlib.rc_context(agg._RC):
        figure = Figure(
            figsize=agg.figure_inches(r.width, r.height), dpi=render.DPI, facecolor=st.background
        )
        canvas = FigureCanvasAgg(figure)
        transform = agg.rig_to_display(r.box, r.scale)
        artists = agg._FrameArtists(figure, r._geometry, transform, st, render.DPI)
        title = Text(
            st.text_pad,
            r.height - (st.text_pad + st.font_size * 0.8),
            f"{r.title}, frame {frame}",
            color=st.text,
            fontproperties=FontProperties(
                fname=agg._FONT, size=agg._points(st.font_size, render.DPI)
            ),
            horizontalalignment="left",
            verticalalignment="baseline",
            transform=IdentityTransform(),
            parse_math=False,
            zorder=len(artists.artists) + 1,
        )
        figure.add_artist(title)
        artists.update(np.asarray(vertices, float), np.asarray(bones, float))
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()


@pytest.mark.parametrize(("triangles", "background"), [(False, "#ffffff"), (True, "#203040")])
def test_png_has_the_pixels_of_matplotlibs_own_figure_drawing(triangles, background):
    from dataclasses import replace

    parts, kinds, vertices, bones = wobbly_rig(triangles=triangles)
    style = replace(STYLE, background=background)
    r = FrameRenderer(
        parts, kinds, (-1.6, -1.4, 1.5, 1.3), size=150, title="ccm_tension-0.5", style=style
    )
    rng = np.random.default_rng(3)
    for frame in [0, 7, 10, 42, 1234, 98765]:
        moved = vertices + rng.normal(0.0, 0.02, vertices.shape)
        png = r.png(moved, bones, frame=frame)
        assert np.array_equal(decode(png), figure_pixels(r, moved, bones, frame)), frame


def test_title_composes_frame_numbers_as_whole_strings_shape():
    from matplotlib.backends.backend_agg import RendererAgg, get_hinting_flag

    from ccm_cli import agg, render

    if not agg._GLYPH_CACHE:
        pytest.skip("matplotlib draws text in one piece")
    r = renderer(size=128)
    r.png(square_rig()[2], BONES, frame=0)
    title = r._canvas.title
    renderer_agg = RendererAgg(128, 128, render.DPI)
    with agg._default_rc():
        font = renderer_agg._prepare_font(title.font)
        flags = get_hinting_flag()
        numbers = [*range(0, 1200, 7), 9999, 10000, 12345, 99999, 1000000]
        for head in ["ccm_tension-0.5, frame ", "lbs, frame ", "psd 2, frame ", "x"]:
            for n in numbers:
                text = f"{head}{n}"
                whole = [
                    (i.ft_object, i.glyph_index, i.x, i.y) for i in font._layout(text, flags=flags)
                ]
                assert title._layout(font, text, flags) == whole, text


def test_png_leaves_the_users_rcparams_as_they_were():
    import matplotlib

    _, _, vertices = square_rig()
    r = renderer(size=48)
    before = r.png(vertices, BONES, frame=2)
    with matplotlib.rc_context({"path.simplify": True, "font.size": 31.0, "lines.linewidth": 7}):
        saved = dict(matplotlib.rcParams)
        assert renderer(size=48).png(vertices, BONES, frame=2) == before
        assert r.png(vertices, BONES, frame=2) == before
        assert dict(matplotlib.rcParams) == saved


def test_encode_png_takes_the_rgb_channels_of_an_rgba_buffer():
    rgba = np.random.default_rng(1).integers(0, 256, (9, 6, 4), dtype=np.uint8)
    assert np.array_equal(decode(encode_png(rgba[..., :3])), rgba[..., :3])
    assert encode_png(rgba[..., :3]) == encode_png(np.ascontiguousarray(rgba[..., :3]))


def test_prepare_changes_no_frame():
    parts, kinds, vertices, bones = wobbly_rig()
    view = (-1.6, -1.4, 1.5, 1.3)
    fresh = FrameRenderer(parts, kinds, view, size=96, title="lbs")
    prepared = FrameRenderer(parts, kinds, view, size=96, title="lbs")
    prepared.prepare()
    for frame in (0, 13):
        assert prepared.png(vertices, bones, frame=frame) == fresh.png(vertices, bones, frame=frame)
