"""Offscreen images: size, content, overlays, animations, snapshot files, profiles."""
import math

import numpy as np
import pytest

from tibrick import plot as R
from tibrick.plot import profiles as P
from tibrick.analysis import fields as F
from tibrick.analysis import fronts as W
from tibrick.theory.continuum import LatticeModel

A1, A2 = 0.03, 0.015


def wall(nx, ny, straight=True):
    """Running-bond centres (x offset a1 on odd courses, half blocks closing them), centred."""
    pts = []
    for j in range(ny):
        y = 2 * A2 * j
        if j % 2 == 0:
            pts += [(2 * A1 * i, y) for i in range(nx)]
        elif straight:
            pts += [(-0.5 * A1, y)] + [(2 * A1 * i + A1, y) for i in range(nx - 1)] + \
                   [(2 * A1 * (nx - 1) + 0.5 * A1, y)]
        else:
            pts += [(2 * A1 * i + A1, y) for i in range(nx)]
    x = np.array(pts)
    return x - 0.5 * (x.min(0) + x.max(0))


def hexes(radius_domain, r=0.1):
    n = int(radius_domain / r) + 2
    j, i = np.mgrid[-n:n + 1, -n:n + 1]
    x = np.column_stack([r * (2 * i + j).ravel(), math.sqrt(3) * r * j.ravel()])
    return x[np.hypot(*x.T) <= radius_domain - r]


def read(path):
    import imageio.v3 as iio
    img = iio.imread(path)
    return img[..., :3].astype(int)


def ring(x, radius, width):
    r = np.hypot(*x.T)
    return np.exp(-0.5 * ((r - radius) / width) ** 2) * (0.3 + np.abs(np.sin(np.arctan2(x[:, 1], x[:, 0]))))


def to_px(info, pts):
    """Data coordinates -> (col, row) image pixels of the map."""
    left, top, w, h = info["axes_px"]
    xmin, xmax, ymin, ymax = info["extent"]
    col = left + (pts[:, 0] - xmin) / (xmax - xmin) * w
    row = top + (ymax - pts[:, 1]) / (ymax - ymin) * h
    return col, row


def light_near(img, col, row, rad=2, level=215):
    hits = []
    for c, r in zip(col, row):
        c, r = int(round(c)), int(round(r))
        patch = img[max(r - rad, 0):r + rad + 1, max(c - rad, 0):c + rad + 1]
        hits.append(bool((patch.min(-1) > level).any()))
    return np.array(hits)


def dark_near(img, col, row, rad=2, level=40):
    hits = []
    for c, r in zip(col, row):
        c, r = int(round(c)), int(round(r))
        patch = img[max(r - rad, 0):r + rad + 1, max(c - rad, 0):c + rad + 1]
        hits.append(bool((patch.max(-1) < level).any()))
    return np.array(hits)


# ---------------------------------------------------------------------------- raster
def test_box_raster_is_the_containing_block():
    x = wall(30, 20)
    hb = F.box_half_sizes(x, (A1, A2))
    ras = R.raster_index(x, "box", (300, 120), half=(A1, A2))
    assert ras.index.shape == (120, 300)
    assert (ras.index >= 0).all()                               # a straight-edged wall tessellates
    xmin, xmax, ymin, ymax = ras.extent
    gx, gy = np.meshgrid(xmin + (np.arange(300) + 0.5) * (xmax - xmin) / 300,
                         ymin + (np.arange(120) + 0.5) * (ymax - ymin) / 120)
    b = ras.index
    assert (np.abs(gx - x[b, 0]) <= hb[b, 0] + 1e-12).all()
    assert (np.abs(gy - x[b, 1]) <= hb[b, 1] + 1e-12).all()
    # jagged edges: the notches are blank, a1 x 2 a2 at each end of every other course
    xj = wall(30, 20, straight=False)
    rj = R.raster_index(xj, "box", (610, 200), half=(A1, A2))
    frac = (rj.index < 0).mean()
    expect = 20 * A1 * 2 * A2 / ((rj.extent[1] - rj.extent[0]) * (rj.extent[3] - rj.extent[2]))
    assert frac == pytest.approx(expect, rel=0.05)


@pytest.mark.parametrize("nx, ny, size, straight, noise", [(30, 20, (300, 120), True, 0.0),
                                                       (30, 20, (601, 203), False, 2e-6),
                                                       (60, 80, (997, 1201), True, 1e-6),
                                                       (7, 5, (1, 1), True, 0.0), (7, 5, (3, 2), True, 0.0)])
def test_box_raster_painted_equals_the_kd_tree_one(nx, ny, size, straight, noise):
    """The painted box raster (the default for maps) gives every pixel the box the k-d
    tree gives it; where the tree finds none (its search stops short of borders
    shifted by f32-sized noise) the painted box still holds the pixel centre within the
    tolerance."""
    from tibrick.plot import maps as M

    x = wall(nx, ny, straight)
    x = x + noise * np.random.default_rng(nx).standard_normal(x.shape)
    tree = M.raster_index(x, "box", size, half=(A1, A2), kdtree=True)
    paint = M.raster_index(x, "box", size, half=(A1, A2), kdtree=False)
    found = tree.index >= 0
    assert np.array_equal(paint.index[found], tree.index[found])
    extra = (paint.index >= 0) & ~found
    assert extra.mean() < 1e-3
    xmin, xmax, ymin, ymax = paint.extent
    gx, gy = np.meshgrid(xmin + (np.arange(size[0]) + 0.5) * (xmax - xmin) / size[0],
                         ymin + (np.arange(size[1]) + 0.5) * (ymax - ymin) / size[1])
    b = paint.index[extra]
    hb = F.box_half_sizes(x, (A1, A2))
    assert (np.abs(gx[extra] - x[b, 0]) <= hb[b, 0] * (1 + M.BOX_EPS)).all()
    assert (np.abs(gy[extra] - x[b, 1]) <= hb[b, 1] * (1 + M.BOX_EPS)).all()


def test_sphere_raster_discs_and_cells():
    x = hexes(2.0)
    discs = R.raster_index(x, "sphere", (400, 400), radius=0.1, fill=False)
    cells = R.raster_index(x, "sphere", (400, 400), radius=0.1, fill=True)
    inside = np.hypot(*np.meshgrid(np.linspace(-1.9, 1.9, 400), np.linspace(-1.9, 1.9, 400))) < 1.5
    f_disc = (discs.index >= 0)[inside].mean()
    assert f_disc == pytest.approx(math.pi / (2 * math.sqrt(3)), abs=0.02)   # hex packing density
    assert (cells.index >= 0)[inside].mean() > 0.999


# ---------------------------------------------------------------------------- images
def test_render_bricks_ring_with_fronts(tmp_path):
    """The synthetic ring on a 200 x 300 running-bond wall with the analytic fronts on top."""
    x = wall(200, 300)
    lm = LatticeModel.bricks()
    t = 1.0e-3
    vals = ring(x, 3.0, 0.2)
    ovl = R.default_overlays(lm, t, (0.0, 0.0))
    info = R.render_field(tmp_path / "ring.png", x, vals, shape_kind="box", half=(A1, A2),
                          title="umag (synthetic ring)", t=t, overlays=ovl, label="umag",
                          width_px=1000, dpi=100)
    img = read(info["path"])
    assert img.shape[:2] == (info["size"][1], info["size"][0])
    assert info["size"][0] == 1000
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50        # a colour map, not a flat image
    # the map really shows the field: hot at the ring, cold at the centre
    col, row = to_px(info, np.array([[0.0, 3.0], [0.0, 0.5]]))
    hot, cold = img[int(row[0]), int(col[0])], img[int(row[1]), int(col[1])]
    assert hot[0] > 100 and hot[0] > 3 * hot[2]                    # turbo's top: dark red
    assert cold[2] > cold[0] and cold.max() < 80                   # turbo's bottom: dark violet
    # the p and s curves are drawn in white (turbo is dark at zero, where fronts run into
    # still ground) where they lie inside the map, and the legend says white too
    assert info["front_color"] == "white"
    for pts, _, _ in ovl:
        ext = info["extent"]
        pts = pts[::8]
        keep = (pts[:, 0] > ext[0] + 0.1) & (pts[:, 0] < ext[1] - 0.1) & \
               (pts[:, 1] > ext[2] + 0.1) & (pts[:, 1] < ext[3] - 0.1)
        c, r = to_px(info, pts[keep])
        near = light_near(img, c, r)
        assert near.mean() > 0.9
    # and the same image without overlays has no white pixels there
    plain = R.render_field(tmp_path / "plain.png", x, vals, shape_kind="box", half=(A1, A2),
                           t=t, width_px=1000, dpi=100)
    c, r = to_px(plain, ovl[0][0][::8])
    assert light_near(read(plain["path"]), c, r).mean() < 0.1


def test_render_signed_spheres(tmp_path):
    x = hexes(4.0)
    lm = LatticeModel.spheres()
    vals = np.sin(np.arctan2(x[:, 1], x[:, 0])) * ring(x, 2.5, 0.3)
    ovl = R.default_overlays(lm, 0.03, (0.0, 0.0))
    info = R.render_field(tmp_path / "s.png", x, vals, shape_kind="sphere", radius=0.1,
                          title="u2", t=0.03, overlays=ovl, label="u2", width_px=640)
    assert info["signed"]
    img = read(info["path"])
    assert img.shape[:2] == (info["size"][1], info["size"][0])
    col, row = to_px(info, np.array([[0.0, 2.5], [0.0, -2.5]]))
    up, down = img[int(row[0]), int(col[0])], img[int(row[1]), int(col[1])]
    assert up[0] > up[2] + 60 and down[2] > down[0] + 60         # RdBu_r: red up, blue down
    c, r = to_px(info, ovl[0][0][::10])
    assert dark_near(img, c, r).mean() > 0.9                      # p circle at 69 m/s * 30 ms


def test_render_fixed_scale_and_nan(tmp_path):
    x = wall(40, 30)
    vals = np.linspace(0, 1, len(x))
    vals[:10] = np.nan
    a = R.render_field(tmp_path / "a.png", x, vals, shape_kind="box", half=(A1, A2),
                       vmax=2.0, width_px=400)
    assert a["vmax"] == 2.0 and not a["signed"]
    assert read(a["path"]).shape[1] == 400


def test_map_pixels_are_the_colour_map_of_the_bodies_values(tmp_path):
    """Inside the axes each pixel is exactly the colour map's colour of the value of the
    body the raster gives it (the background where none, and for NaN): the map is put
    on the figure's pixels as it is, not resampled."""
    import matplotlib

    x = wall(30, 24)
    vals = np.linspace(0.0, 1.0, len(x)) ** 2
    vals[:7] = np.nan
    info = R.render_field(tmp_path / "m.png", x, vals, shape_kind="box", half=(A1, A2), width_px=520,
                          normalise=False, vmax=1.0)
    img = read(info["path"])
    left, top, w, h = info["axes_px"]
    ext = info["extent"]
    ras = R.raster_index(x, "box", (w, h), half=(A1, A2), extent=ext)
    cm = matplotlib.colormaps["turbo"].with_extremes(bad="white")
    v = np.where(ras.index >= 0, vals[np.maximum(ras.index, 0)], np.nan)[::-1]      # rows from the top
    want = np.asarray(cm(v, bytes=True))[..., :3].astype(int)
    got = img[top:top + h, left:left + w]
    inner = (slice(2, -2), slice(2, -2))                                             # the spines lie on the rim
    assert np.array_equal(got[inner], want[inner])


def test_map_image_drawn_as_is_equals_matplotlibs_resampled_one(tmp_path, monkeypatch):
    """The map's pixels handed to the renderer as they are (maps._PixelImage) give the
    image matplotlib's own figure image gives (its resampling at scale 1), fronts,
    legend and colour bar included."""
    from matplotlib.image import FigureImage

    from tibrick.plot import maps as M

    x = wall(40, 30)
    vals = ring(x, 0.5, 0.1) * np.sign(x[:, 0] + 1e-9)
    ovl = R.default_overlays(LatticeModel.bricks(), 2e-4, (0.0, 0.0))
    kw = dict(shape_kind="box", half=(A1, A2), overlays=ovl, source=(0.0, 0.0), width_px=700, title="u1", t=2e-4)
    fast = R.render_field(tmp_path / "fast.png", x, vals, **kw)
    monkeypatch.setattr(M, "_pixel_image_class", lambda: FigureImage)
    slow = R.render_field(tmp_path / "slow.png", x, vals, **kw)
    assert np.array_equal(read(fast["path"]), read(slow["path"]))


def test_render_snapshot_files(tmp_path):
    x = wall(60, 50)
    run = tmp_path / "run"
    (run / "snapshots").mkdir(parents=True)
    rng = np.random.default_rng(3)
    for t in (0.0005, 0.001):
        u = np.zeros((len(x), 3))
        u[:, 1] = ring(x, 4495.0 * t * 0.5, 0.1)
        u[:, 0] = 0.1 * rng.standard_normal(len(x)) * u[:, 1]
        np.savez(run / "snapshots" / f"t_{t:g}.npz", x=x, u=u, v=np.zeros_like(u))
    lm = LatticeModel.bricks()
    paths = R.render_snapshot(run, ["umag", "u1", "hydrostatic", "max_shear"], lm, "center",
                              width_px=500)
    names = sorted(p.split("/")[-1] for p in paths)
    assert names == sorted(f"{f}_t{t}.png" for f in ("umag", "u1", "hydrostatic", "max_shear")
                           for t in ("0.0005", "0.001"))
    assert all((run / n).stat().st_size > 1000 for n in names)
    one = R.render_snapshot(run / "snapshots" / "t_0.001.npz", ["theta3"], lm, out_dir=tmp_path / "o",
                            width_px=400)
    assert one == [str(tmp_path / "o" / "theta3_t0.001.png")]
    assert R.render_snapshot(run, ["umag"], lm, t=0.0009, out_dir=tmp_path / "p", width_px=400) == \
        [str(tmp_path / "p" / "umag_t0.001.png")]


def test_animation_gif_and_mp4(tmp_path):
    import imageio.v3 as iio
    x = wall(50, 40)
    lm = LatticeModel.bricks()
    frames = [(t, ring(x, 4495.0 * t, 0.08)) for t in (1e-4, 2e-4, 3e-4)]
    gif = R.render_animation(tmp_path / "a.gif", frames, x, shape_kind="box", half=(A1, A2),
                             overlays=lambda t: R.default_overlays(lm, t, (0, 0)), title="umag",
                             label="umag", width_px=320, fps=4)
    assert gif.endswith(".gif")
    imgs = iio.imread(gif, index=None)
    assert imgs.shape[0] == 3 and imgs.shape[1] % 16 == 0 and imgs.shape[2] % 16 == 0
    assert not np.array_equal(imgs[0], imgs[2])
    mp4 = R.render_animation(tmp_path / "a.mp4", frames, x, shape_kind="box", half=(A1, A2),
                             width_px=320, fps=4)
    # a real MP4 (imageio-ffmpeg is a dependency): the ISO base media 'ftyp' box, H.264, 3 frames
    # that ffmpeg reads back with the size written
    assert mp4 == str(tmp_path / "a.mp4")
    head = (tmp_path / "a.mp4").read_bytes()[:64]
    assert head[4:8] == b"ftyp"
    import imageio.v2 as iio2
    with iio2.get_reader(mp4, format="FFMPEG") as rd:
        meta = rd.get_meta_data()
        back = [im for im in rd]
    assert meta["codec"].startswith("h264") and meta["fps"] == pytest.approx(4)
    assert len(back) == 3 and back[0].shape == imgs[0].shape[:2] + (3,)
    assert back[0].std() > 10                                  # a picture, not a blank frame
    assert not np.array_equal(back[0], back[2])


def test_profiles(tmp_path):
    lm = LatticeModel.bricks()
    d = np.linspace(0, 10, 400)
    secs = []
    for name, wave, ang in (("P-P", "p", 90.0), ("S-S", "s", 0.0)):
        curves = []
        for t in (1e-3, 2e-3):
            fr = W.front_distance(lm, t, ang, wave)
            curves.append({"t": t, "dist": d, "values": np.exp(-((d - fr + 0.3) / 0.2) ** 2),
                           "front": fr, "crest": fr - 0.3})
        secs.append({"name": name, "curves": curves})
    out = P.render_profiles(tmp_path / "prof.png", secs, title="profiles")
    img = read(out)
    assert img.shape[0] > 300 and len(np.unique(img.reshape(-1, 3), axis=0)) > 20


def test_profiles_from_snapshots(tmp_path):
    """Sections through synthetic snapshots: crests tracked, speed as put in."""
    lm = LatticeModel.bricks()
    x = wall(200, 260)
    files = []
    cp = lm.speeds([90.0])["p"][0]
    cs = lm.speeds([0.0])["s"][0]
    for t in (0.6e-3, 1.0e-3):
        u = np.zeros((len(x), 3))
        r = np.hypot(*x.T)
        u[:, 1] = np.exp(-0.5 * ((r - cp * t) / 0.15) ** 2) * (np.abs(x[:, 1]) > np.abs(x[:, 0]))
        u[:, 1] += np.exp(-0.5 * ((r - cs * t) / 0.15) ** 2) * (np.abs(x[:, 0]) > np.abs(x[:, 1]))
        f = tmp_path / f"t_{t:g}.npz"
        np.savez(f, x=x, u=u, v=u * 0)
        files.append(f)
    res = W.profiles_from_snapshots(files, lm, window=0.5)
    assert res["speeds"]["p"]["measured"] == pytest.approx(cp, rel=0.01)
    assert res["speeds"]["s"]["measured"] == pytest.approx(cs, rel=0.01)
    assert res["speeds"]["p"]["predicted"] == pytest.approx(cp, rel=1e-4)
    P.render_profiles(tmp_path / "pp.png", res["sections"])
    assert (tmp_path / "pp.png").stat().st_size > 1000


def test_mp4_never_falls_back_to_gif(tmp_path, monkeypatch):
    """Asked for an MP4, ffmpeg failing: a one-line InputError (exit 2), and no file, GIF or MP4."""
    import imageio.v2 as iio2
    from tibrick.errors import InputError

    def broken(*a, **k):
        raise RuntimeError("no ffmpeg\nhere")

    monkeypatch.setattr(iio2, "get_writer", broken)
    x = wall(20, 16)
    frames = [(t, np.hypot(*x.T) * t) for t in (1.0, 2.0)]
    with pytest.raises(InputError, match="cannot write the MP4 animation: ffmpeg failed: no ffmpeg here") as exc:
        R.render_animation(tmp_path / "b.mp4", frames, x, shape_kind="box", half=(A1, A2), width_px=240)
    assert "\n" not in str(exc.value) and '"gif"' in str(exc.value)
    assert not (tmp_path / "b.gif").exists() and not (tmp_path / "b.mp4").exists()


def test_mp4_without_ffmpeg_exits_2_before_the_run(tmp_path):
    """tibrick run with output.animation = "mp4" and no ffmpeg: exit 2, one line, before any
    step is taken (nothing written), never a GIF in its place."""
    import os
    import subprocess
    import sys

    scene = tmp_path / "s.toml"
    scene.write_text('[wall]\nnx = 4\nny = 4\n[[excitation]]\nkind = "pulse"\ndof = "u2"\namplitude = 1e-4\n'
                     'omega = 4e4\n[time]\nt_end = 4e-4\n[output]\nsnapshots = [4e-4]\nanimation = "mp4"\n'
                     'frames = 2\n')
    env = {**os.environ, "IMAGEIO_FFMPEG_EXE": str(tmp_path / "no-such-ffmpeg")}
    r = subprocess.run([sys.executable, "-m", "tibrick", "run", str(scene), "--out", str(tmp_path / "out"),
                        "--quiet"], capture_output=True, text=True, env=env)
    lines = [ln for ln in r.stderr.splitlines() if "ticache.lock" not in ln]
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and 'output.animation = "mp4"' in lines[0] and "ffmpeg" in lines[0], lines
    assert not (tmp_path / "out").exists()
