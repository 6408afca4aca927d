"""PNG figures (lsdem.analysis.figures): each is a real, non-blank PNG written atomically."""

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread
from scipy.special import erf

from lsdem.analysis import figures as fg
from lsdem.analysis import measures as ms

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
R = 0.1


def read_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    image = imread(path)
    colours = np.unique(image[..., :3].reshape(-1, 3), axis=0)
    assert len(colours) > 1, "the image is blank"
    return image


def only(folder, name):
    """The folder holds exactly the PNG: no temporary file was left behind."""
    assert sorted(p.name for p in folder.iterdir()) == [name]
    return folder / name


def bed(n=600, seed=0):
    rng = np.random.default_rng(seed)
    rho = 0.09 * np.sqrt(rng.random(n))
    phi = rng.uniform(np.pi, 2 * np.pi, n)  # lower half of the drum
    pos = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(-0.01, 0.01, n)])
    return pos, (pos[:, 0] >= 0).astype(int), np.full(n, 3e-3)


def colour_masks(image):
    rgb = image[..., :3].astype(float)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    blue = (b > 0.6) & (r < 0.35) & (g < 0.45)
    red = (r > 0.6) & (g < 0.3) & (b < 0.3)
    return blue, red


def colour_pixels(image):
    blue, red = colour_masks(image)
    return int(blue.sum()), int(red.sum())


def test_snapshot_draws_both_species(tmp_path):
    pos, sp, rad = bed()
    path = fg.plot_snapshot(pos, sp, rad, R, tmp_path / "snap.png", title="t = 0 s")
    image = read_png(only(tmp_path, "snap.png"))
    assert path == tmp_path / "snap.png"
    blue, red = colour_pixels(image)
    total = image.shape[0] * image.shape[1]
    assert blue > 0.01 * total and red > 0.01 * total
    # Blue particles (x < 0) are drawn left of the red ones (x >= 0), and nothing of
    # either colour lies on the other's side of the dividing column.
    blue_cols = np.nonzero(colour_masks(image)[0])[1]
    red_cols = np.nonzero(colour_masks(image)[1])[1]
    assert np.percentile(blue_cols, 99) < np.percentile(red_cols, 1) + 5


def test_snapshot_with_one_species_has_no_red(tmp_path):
    pos, _, rad = bed()
    image = read_png(fg.plot_snapshot(pos, np.zeros(len(pos), int), rad, R, tmp_path / "a.png"))
    blue, red = colour_pixels(image)
    assert blue > 0 and red == 0


def test_snapshot_bad_input(tmp_path):
    pos, sp, rad = bed(20)
    with pytest.raises(ValueError, match="species"):
        fg.plot_snapshot(pos, sp + 1, rad, R, tmp_path / "x.png")
    with pytest.raises(ValueError, match="radius"):
        fg.plot_snapshot(pos, sp, rad[:-1], R, tmp_path / "x.png")
    assert list(tmp_path.iterdir()) == []


def test_velocity_field_figure(tmp_path):
    pos, _, _ = bed(3000)
    vel = np.column_stack([-2.0 * pos[:, 1], 2.0 * pos[:, 0], np.zeros(len(pos))])
    field = ms.velocity_field(pos, vel, R, bins=12)
    fg.plot_velocity_field(field, R, tmp_path / "v.png", title="30 rpm")
    image = read_png(only(tmp_path, "v.png"))
    # A colour map with a colour bar holds many distinct colours, not a few line colours.
    assert len(np.unique(image[..., :3].reshape(-1, 3), axis=0)) > 50


def test_lacey_figure_with_and_without_fit(tmp_path):
    t = np.linspace(0, 20, 41)
    M = erf(0.15 * t)
    fg.plot_lacey(t, M, tmp_path / "m.png", label="S_r = 1.0")
    read_png(only(tmp_path, "m.png"))
    fg.plot_lacey(t, M, tmp_path / "m.png", M_r=0.15, t0=0.0)  # overwrites in place
    read_png(only(tmp_path, "m.png"))


def test_series_pdf_and_curves(tmp_path):
    t = np.linspace(0, 5, 50)
    fg.plot_series(t, {"translational": t**2, "rotational": np.sqrt(t)}, tmp_path / "e.png",
                   ylabel="energy (J)")
    read_png(only(tmp_path, "e.png"))
    (tmp_path / "e.png").unlink()

    c, d = ms.normal_force_pdf(np.random.default_rng(0).exponential(1.0, 5000), bins=20)
    fg.plot_force_pdf({"sphere": (c, d), "N = 5": (c, 0.9 * d)}, tmp_path / "f.png")
    read_png(only(tmp_path, "f.png"))
    (tmp_path / "f.png").unlink()

    curves = {"30 rpm": ([0.8, 0.9, 1.0], [0.1, 0.15, 0.2]), "60 rpm": ([0.8, 0.9, 1.0],
                                                                        [0.2, 0.3, 0.35])}
    for kind in ("line", "marker"):
        fg.plot_curves(curves, tmp_path / "c.png", "sphericity", "M_r (1/s)", kind=kind)
        read_png(only(tmp_path, "c.png"))
    with pytest.raises(ValueError, match="kind"):
        fg.plot_curves(curves, tmp_path / "c.png", "x", "y", kind="bar")
    with pytest.raises(ValueError, match="length"):
        fg.plot_series(t, {"bad": t[:-1]}, tmp_path / "s.png", ylabel="y")
    with pytest.raises(ValueError, match="non-empty dict"):
        fg.plot_force_pdf({}, tmp_path / "p.png")
    only(tmp_path, "c.png")


def test_failed_save_leaves_old_file_and_no_temporary(tmp_path, monkeypatch):
    t = np.linspace(0, 1, 10)
    target = fg.plot_series(t, {"a": t}, tmp_path / "s.png", ylabel="y")
    before = target.read_bytes()

    def broken(self, *args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(OSError, match="disk full"):
        fg.plot_series(t, {"b": -t}, target, ylabel="y")
    assert only(tmp_path, "s.png").read_bytes() == before


def test_creates_missing_folder(tmp_path):
    t = np.linspace(0, 1, 10)
    path = fg.plot_series(t, {"a": t}, tmp_path / "analysis" / "s.png", ylabel="y")
    read_png(only(tmp_path / "analysis", "s.png"))
    assert path.parent.name == "analysis"
