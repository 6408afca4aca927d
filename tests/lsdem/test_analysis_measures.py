"""The paper's measures (lsdem.analysis.measures) against known answers.

Each measure is checked on data whose answer is known beforehand: an analytic value,
a hand-worked case, or a statistical band derived here from the sampling model.
"""

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from scipy.special import erf

from lsdem.analysis import measures as ms

# --------------------------------------------------------------------------- Lacey index

BOX_LO = np.array([-0.05, -0.03, -0.01])
BOX_HI = np.array([0.05, 0.0, 0.01])
N_BED = 4000
H = 0.01  # cube side, m


def random_bed(seed=0):
    """Dense random bed: N_BED centres uniform in the box, red where x >= 0."""
    rng = np.random.default_rng(seed)
    pos = BOX_LO + (BOX_HI - BOX_LO) * rng.random((N_BED, 3))
    species = (pos[:, 0] >= 0.0).astype(int)
    return pos, species


def test_lacey_segregated_bed_on_aligned_grid_is_exactly_zero():
    # With x = 0 on a cube face every cube is pure (a_i in {0, 1}) and, by count,
    # S^2 = p(1-p)^2 + (1-p)p^2 = p(1-p) = S0^2, so M = 0 exactly.
    pos, sp = random_bed()
    vol = np.full(N_BED, 1e-9)
    for by in ("number", "volume"):
        r = ms.lacey_index(pos, sp, vol, H, by=by, origin=BOX_LO)
        assert r.S2 == pytest.approx(r.S0_2, rel=1e-12)
        assert abs(r.M) < 1e-12


def test_lacey_segregated_bed_bound_from_interface_cubes():
    # By count, sum k_i a_i = p and sum k_i = 1, so S0^2 - S^2 = sum k_i a_i (1 - a_i):
    # only mixed cubes contribute, each at most k_i / 4.  Only the one column of cubes
    # straddling x = 0 can be mixed, so with f the share of particles in that slab
    #     0 <= M <= f / (4 p (1 - p) (1 - 1/N_a)).
    pos, sp = random_bed()
    vol = np.full(N_BED, 1e-9)
    origin = BOX_LO - np.array([0.5 * H, 0.0, 0.0])  # x = 0 mid-cube: worst case
    r = ms.lacey_index(pos, sp, vol, H, by="number", origin=origin)
    k = np.floor((0.0 - origin[0]) / H)
    slab_lo = origin[0] + k * H
    f = np.mean((pos[:, 0] >= slab_lo) & (pos[:, 0] < slab_lo + H))
    bound = f / (4.0 * r.p * (1.0 - r.p) * (1.0 - 1.0 / r.N_a))
    assert bound < 0.15
    assert -1e-12 <= r.M <= bound
    # The interface cubes are about half-and-half, so M sits near the bound, not at 0.
    assert r.M > 0.5 * bound
    # Default origin (the minimum corner) gives a valid small value too.
    r_default = ms.lacey_index(pos, sp, vol, H, by="number")
    assert -1e-12 <= r_default.M < 0.15


def _cube_counts(pos, origin, h):
    _, counts = np.unique(np.floor((pos - origin) / h).astype(int), axis=0, return_counts=True)
    return counts


def test_lacey_random_relabelling_is_one_within_derived_band():
    # Random relabelling draws X_i red in cube i hypergeometrically:
    #   E[S^2] = p q (n_c - 1)/(N - 1), so E[M] = (1 - (n_c-1)/(N-1)) / (1 - n_c/N) ~ 1.
    # Per cube (X - n p)^2/(N n) has variance [p q (1 - 6 p q)/n + 2 p^2 q^2]/N^2
    # (binomial moments), which sums over cubes to Var S^2; sigma_M = sigma_S/(S0^2 - Sr^2).
    pos, sp = random_bed()
    vol = np.full(N_BED, 1e-9)
    origin = pos.min(axis=0)
    n_i = _cube_counts(pos, origin, H)
    n_c, N = n_i.size, N_BED
    p = sp.mean()
    q = 1.0 - p
    expected = (1.0 - (n_c - 1) / (N - 1)) / (1.0 - n_c / N)
    var_s2 = np.sum((p * q * (1 - 6 * p * q) / n_i + 2 * p**2 * q**2) / N**2)
    sigma = np.sqrt(var_s2) / (p * q * (1.0 - n_c / N))
    assert sigma < 0.01

    values = []
    for seed in range(20):
        shuffled = np.random.default_rng(100 + seed).permutation(sp)
        r = ms.lacey_index(pos, shuffled, vol, H, by="number")
        assert r.occupied_cubes == n_c
        assert abs(r.M - expected) < 5 * sigma
        values.append(r.M)
    values = np.array(values)
    assert abs(values.mean() - expected) < 5 * sigma / np.sqrt(values.size)
    # The spread itself matches the derived sigma (within a factor of two).
    assert 0.5 < values.std(ddof=1) / sigma < 2.0


def hand_bed():
    """Three unit cubes along x: A holds 2 red + 2 blue, B 2 blue, C 4 red."""
    x = np.array([0.1, 0.3, 0.5, 0.7, 1.2, 1.6, 2.1, 2.3, 2.5, 2.7])
    pos = np.stack([x, np.full(10, 0.5), np.full(10, 0.5)], axis=1)
    sp = np.array([1, 1, 0, 0, 0, 0, 1, 1, 1, 1])
    return pos, sp


def _lacey_by_hand(k, a, a_bar, n_particles, n_cubes):
    s2 = sum(ki * (ai - a_bar) ** 2 for ki, ai in zip(k, a)) / sum(k)
    s0 = a_bar * (1 - a_bar)
    sr = s0 / Fraction(n_particles, n_cubes)
    return (s0 - s2) / (s0 - sr), s2, s0, sr


def test_lacey_hand_worked_case_by_number_and_volume():
    pos, sp = hand_bed()
    k = [Fraction(4, 10), Fraction(2, 10), Fraction(4, 10)]
    # By count: a = (1/2, 0, 1), a_bar = 6/10 -> M = 25/42.
    m_num, s2, s0, sr = _lacey_by_hand(
        k, [Fraction(1, 2), Fraction(0), Fraction(1)], Fraction(6, 10), 10, 3
    )
    r = ms.lacey_index(pos, sp, np.ones(10), 1.0, by="number", origin=np.zeros(3))
    assert m_num == Fraction(25, 42)
    assert r.M == pytest.approx(float(m_num), abs=1e-14)
    assert (r.S2, r.S0_2, r.Sr_2) == pytest.approx((float(s2), float(s0), float(sr)), abs=1e-14)
    assert r.occupied_cubes == 3 and r.N_a == pytest.approx(10 / 3) and r.p == pytest.approx(0.6)

    # By volume, red particles twice the volume of blue ones:
    # a = (4/6, 0, 8/8), a_bar = 12/16 -> M = 68/189.
    vol = np.where(sp == 1, 2.0, 1.0)
    m_vol, *_ = _lacey_by_hand(
        k, [Fraction(4, 6), Fraction(0), Fraction(1)], Fraction(12, 16), 10, 3
    )
    rv = ms.lacey_index(pos, sp, vol, 1.0, by="volume", origin=np.zeros(3))
    assert m_vol == Fraction(68, 189)
    assert rv.M == pytest.approx(float(m_vol), abs=1e-14)
    assert rv.p == pytest.approx(0.75)
    # The count share ignores volumes entirely.
    rn = ms.lacey_index(pos, sp, vol, 1.0, by="number", origin=np.zeros(3))
    assert rn.M == pytest.approx(float(m_num), abs=1e-14)


def test_lacey_number_and_volume_agree_for_equal_volumes():
    pos, sp = random_bed()
    sp = np.random.default_rng(3).permutation(sp)
    vol = np.full(N_BED, 4e-9)
    a = ms.lacey_index(pos, sp, vol, H, by="number")
    b = ms.lacey_index(pos, sp, vol, H, by="volume")
    assert a.M == pytest.approx(b.M, rel=1e-12)
    # Unequal volumes change the volume shares, hence M.
    vol2 = np.random.default_rng(4).uniform(1e-9, 8e-9, N_BED)
    c = ms.lacey_index(pos, sp, vol2, H, by="volume")
    assert abs(c.M - a.M) > 1e-3


def test_lacey_series_uses_one_grid_for_all_frames():
    pos, sp = random_bed()
    mixed = np.random.default_rng(7).permutation(sp)
    # Frame 1 is frame 0 shifted, so the shared origin differs from frame 0's minimum.
    frames = np.stack([pos, pos + np.array([0.004, 0.002, 0.0])])
    vol = np.full(N_BED, 1e-9)
    origin = frames.reshape(-1, 3).min(axis=0)
    series = ms.lacey_series(frames, sp, vol, H)
    assert series.shape == (2,)
    for f in range(2):
        assert series[f] == ms.lacey_index(frames[f], sp, vol, H, origin=origin).M
    # An explicit origin is used as given.
    series_o = ms.lacey_series(frames, mixed, vol, H, origin=BOX_LO)
    assert series_o[0] == ms.lacey_index(pos, mixed, vol, H, origin=BOX_LO).M
    assert np.all(np.abs(series_o - 1.0) < 0.05)


def test_lacey_bad_input():
    pos, sp = hand_bed()
    vol = np.ones(10)
    with pytest.raises(ValueError, match="both species"):
        ms.lacey_index(pos, np.zeros(10, int), vol, 1.0)
    with pytest.raises(ValueError, match="0 \\(blue\\) or 1"):
        ms.lacey_index(pos, np.where(sp == 1, 2, 0), vol, 1.0)
    with pytest.raises(ValueError, match="species must have shape"):
        ms.lacey_index(pos, sp[:5], vol, 1.0)
    with pytest.raises(ValueError, match="position"):
        ms.lacey_index(pos[:, :2], sp, vol, 1.0)
    with pytest.raises(ValueError, match="empty"):
        ms.lacey_index(np.zeros((0, 3)), np.zeros(0, int), np.zeros(0), 1.0)
    with pytest.raises(ValueError, match="by must be"):
        ms.lacey_index(pos, sp, vol, 1.0, by="mass")
    with pytest.raises(ValueError, match="cube_size"):
        ms.lacey_index(pos, sp, vol, 0.0)
    with pytest.raises(ValueError, match="volume must be positive"):
        ms.lacey_index(pos, sp, np.zeros(10), 1.0)
    with pytest.raises(ValueError, match="N_a = 1"):
        ms.lacey_index(pos, sp, vol, 1e-3)
    with pytest.raises(ValueError, match="origin"):
        ms.lacey_index(pos, sp, vol, 1.0, origin=np.zeros(2))
    with pytest.raises(ValueError, match="positions"):
        ms.lacey_series(pos, sp, vol, 1.0)


# --------------------------------------------------------------------------- mixing rate


@pytest.mark.parametrize("rate", [0.05, 0.2, 1.0])
def test_fit_mixing_rate_recovers_rate_with_honest_stderr(rate):
    time = np.linspace(0.0, 3.0 / rate, 150)
    truth = erf(rate * time)
    fits, errs = [], []
    for seed in range(40):
        noisy = truth + 0.03 * np.random.default_rng(seed).standard_normal(time.size)
        fit = ms.fit_mixing_rate(time, noisy)
        assert fit.M0 == 0.0 and fit.model == "erf(M_r t)" and fit.frames == time.size
        assert 0.0 < fit.stderr < 0.1 * rate
        assert abs(fit.rate - rate) < 5.0 * fit.stderr
        # M0 = 0 data: the default fit's residual is the noise, nothing more.
        assert fit.residual == pytest.approx(0.03, rel=0.2)
        fits.append(fit.rate)
        errs.append(fit.stderr)
    fits = np.array(fits)
    # The reported stderr matches the scatter of the estimates over seeds.
    assert 0.5 < fits.std(ddof=1) / np.mean(errs) < 2.0
    assert abs(fits.mean() - rate) < 4.0 * fits.std(ddof=1) / np.sqrt(fits.size)


def test_fit_mixing_rate_honours_t0():
    rate, t0 = 0.3, 2.0
    time = np.linspace(0.0, 12.0, 200)
    truth = np.where(time >= t0, erf(rate * (time - t0)), 0.0)
    noisy = truth + 0.03 * np.random.default_rng(11).standard_normal(time.size)
    fit = ms.fit_mixing_rate(time, noisy, t0=t0)
    assert abs(fit.rate - rate) < 5 * fit.stderr
    assert fit.frames == np.count_nonzero(time >= t0)
    # Ignoring t0 misreads the delayed curve as a slower one.
    wrong = ms.fit_mixing_rate(time, noisy)
    assert wrong.rate < rate - 5 * wrong.stderr


def test_fit_mixing_rate_residual_is_the_rms_misfit():
    time = np.linspace(0.0, 10.0, 60)
    exact = ms.fit_mixing_rate(time, erf(0.4 * time))
    assert exact.rate == pytest.approx(0.4, rel=1e-6) and exact.residual < 1e-6
    bumped = erf(0.4 * time) + 0.05 * np.sin(3.0 * time)
    fit = ms.fit_mixing_rate(time, bumped)
    model = erf(fit.rate * time)
    assert fit.residual == pytest.approx(np.sqrt(np.mean((bumped - model) ** 2)), rel=1e-12)


M0_TRUE, SIGMA = 0.3, 0.02


@pytest.mark.parametrize("rate", [0.2, 1.0])
def test_fit_m0_recovers_m0_and_rate_and_its_residual_is_the_noise(rate):
    time = np.linspace(0.0, 3.0 / rate, 100)
    truth = M0_TRUE + (1.0 - M0_TRUE) * erf(rate * time)
    fits, errs, m0s, residuals = [], [], [], []
    for seed in range(60):
        noisy = truth + SIGMA * np.random.default_rng(seed).standard_normal(time.size)
        fit = ms.fit_mixing_rate(time, noisy, fit_m0=True)
        assert fit.model == "M0 + (1 - M0) erf(M_r t)"
        assert fit.M0 == noisy[0]  # taken from the first frame, not fitted
        assert abs(fit.rate - rate) < 5.0 * fit.stderr
        fits.append(fit.rate)
        errs.append(fit.stderr)
        m0s.append(fit.M0)
        residuals.append(fit.residual)
    fits = np.array(fits)
    assert np.mean(m0s) == pytest.approx(M0_TRUE, abs=4 * SIGMA / np.sqrt(len(m0s)))
    assert abs(fits.mean() - rate) < 4.0 * fits.std(ddof=1) / np.sqrt(fits.size)
    # The stderr counts the first frame's noise in M0 too: it matches the scatter over seeds.
    assert 0.75 < fits.std(ddof=1) / np.mean(errs) < 1.33
    # The residual of the right model is the noise (the first frame lies on the model: (n-1)/n of it).
    assert np.mean(residuals) == pytest.approx(SIGMA * np.sqrt(1 - 1 / time.size), rel=0.05)


def test_the_m0_zero_fit_of_a_partly_mixed_start_has_a_large_residual():
    rate = 0.5
    time = np.linspace(0.0, 6.0, 50)
    noisy = M0_TRUE + (1.0 - M0_TRUE) * erf(rate * time) + SIGMA * np.random.default_rng(3).standard_normal(50)
    paper = ms.fit_mixing_rate(time, noisy)
    measured = ms.fit_mixing_rate(time, noisy, fit_m0=True)
    assert paper.residual > 3.0 * SIGMA       # Eq. (15) with M0 = 0 misses the data
    assert measured.residual < 1.3 * SIGMA    # the measured start fits it to the noise
    assert paper.rate > rate + 5 * paper.stderr  # and M0 = 0 reads the head start as a faster rate
    assert abs(measured.rate - rate) < 5 * measured.stderr


def test_fit_mixing_rate_bad_input():
    with pytest.raises(ValueError, match="same shape"):
        ms.fit_mixing_rate(np.arange(5.0), np.arange(4.0))
    with pytest.raises(ValueError, match="two frames"):
        ms.fit_mixing_rate(np.array([0.0, 1.0]), np.array([0.0, 0.5]))
    with pytest.raises(ValueError, match="NaN"):
        ms.fit_mixing_rate(np.arange(5.0), np.array([0, 0.1, np.nan, 0.5, 0.6]))
    with pytest.raises(ValueError, match="already mixed"):
        ms.fit_mixing_rate(np.arange(5.0), np.array([1.0, 0.98, 1.0, 0.99, 1.0]), fit_m0=True)


# --------------------------------------------------------------------------- angle of repose

R_DRUM = 0.1
R_P = 1e-3
L_DRUM = 0.02


def disk_points(n, seed, limit=R_DRUM - R_P):
    """Uniform points in the disk of radius ``limit`` (x, y) and z in the drum length."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-limit, limit, (int(1.4 * n), 2))
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) < limit][:n]
    z = rng.uniform(-L_DRUM / 2, L_DRUM / 2, pts.shape[0])
    return np.column_stack([pts, z])


def inclined_bed(slope, intercept, seed=0, n=40000, surface=None):
    """Particles filling the drum disk below y = slope x + intercept (+ surface(x))."""
    pts = disk_points(n, seed)
    line = slope * pts[:, 0] + intercept
    if surface is not None:
        line = line + surface(pts[:, 0])
    bed = pts[pts[:, 1] + R_P < line]
    return bed, np.full(bed.shape[0], R_P)


@pytest.mark.parametrize("angle", [10.0, 20.0, 30.0, 45.0])
@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("fill", [-0.3, 0.0, 0.3])
def test_repose_angle_of_inclined_beds(angle, sign, fill):
    # fill > 0 puts the line above the axis: the columns beyond the chord end at the
    # wall and must not be taken for the free surface.
    slope = sign * np.tan(np.radians(angle))
    pos, rad = inclined_bed(slope, fill * R_DRUM, seed=int(angle) + int(10 * fill))
    res = ms.repose_angle(pos, rad, R_DRUM)
    assert abs(res.angle_deg - angle) < 0.5
    assert np.sign(res.slope) == sign
    assert res.surface_x.shape == res.surface_y.shape and res.surface_x.size >= 10
    # The fitted points lie just under the surface line: no top is above it, and a
    # column's highest top typically sits within the line's rise across the column
    # (width 4 r by default) plus a sampling gap (mean ~0.2 mm at this density; the
    # gap is exponential, so single columns can sit lower: check the median).
    resid = slope * res.surface_x + fill * R_DRUM - res.surface_y
    assert np.all(resid > -1e-12)
    assert np.median(resid) < abs(slope) * 4 * R_P + 1e-3


def test_repose_angle_ignores_curved_ends_of_an_s_shaped_surface():
    # Straight in the middle, bent up at the upper end and down at the lower end of
    # the chord (a cascading bed's S), bent only where |u| > 0.7 of the half-chord.
    slope, c = np.tan(np.radians(30.0)), -0.02
    x_lo, x_hi = ms._chord_from_line(slope, c, R_DRUM)
    mid, half = 0.5 * (x_lo + x_hi), 0.5 * (x_hi - x_lo)

    def bend(x):
        u = (x - mid) / half
        return 0.04 * np.sign(u) * np.clip(np.abs(u) - 0.7, 0.0, None) ** 2 / 0.09

    pos, rad = inclined_bed(slope, c, seed=5, surface=bend)
    res = ms.repose_angle(pos, rad, R_DRUM)
    assert abs(res.angle_deg - 30.0) < 0.5
    # Fitting the whole chord would be fooled by the bends.
    whole = ms.repose_angle(pos, rad, R_DRUM, central_fraction=1.0)
    assert abs(whole.angle_deg - 30.0) > 1.0


def test_repose_series_with_an_unfittable_frame():
    n = 30000
    pos20, _ = inclined_bed(np.tan(np.radians(20.0)), 0.0, seed=1, n=n)
    pos35, _ = inclined_bed(-np.tan(np.radians(35.0)), 0.0, seed=2, n=n)
    m = min(pos20.shape[0], pos35.shape[0])
    rad = np.full(m, R_P)
    # A clump narrower than one column has no surface to fit.
    clump = np.random.default_rng(3).uniform(-1e-3, 1e-3, (m, 3)) + np.array([0, -0.09, 0])
    frames = np.stack([pos20[:m], clump, pos35[:m]])
    series = ms.repose_series(frames, rad, R_DRUM, central_fraction=0.6)
    assert series.shape == (3,)
    assert abs(series[0] - 20.0) < 0.5 and abs(series[2] - 35.0) < 0.5
    assert np.isnan(series[1])
    assert series[0] == ms.repose_angle(pos20[:m], rad, R_DRUM).angle_deg
    with pytest.raises(ValueError, match="no free-surface line"):
        ms.repose_angle(clump, rad, R_DRUM)


def test_repose_bad_input():
    pos, rad = inclined_bed(0.3, 0.0, n=2000)
    with pytest.raises(ValueError, match="radius must have shape"):
        ms.repose_angle(pos, rad[:-1], R_DRUM)
    with pytest.raises(ValueError, match="central_fraction"):
        ms.repose_angle(pos, rad, R_DRUM, central_fraction=0.0)
    with pytest.raises(ValueError, match="drum_radius"):
        ms.repose_angle(pos, rad, -1.0)
    with pytest.raises(ValueError, match="unknown repose options"):
        ms.repose_series(pos[None], rad, R_DRUM, percentile=90)
    with pytest.raises(ValueError, match="positions"):
        ms.repose_series(pos, rad, R_DRUM)


# --------------------------------------------------------------------------- coordination


def test_coordination_hand_built_contacts():
    # frame 0: pair (0,1) touches in two patches, pair (1,2) once; particle 0 touches
    #          the drum (-1) in two patches, particle 3 a flat wall (-2).
    #          -> 2 pairs, 2 wall contacts: particle = 2*2/4, wall = 2/4
    # frame 1: no contact at all -> 0, 0
    # frame 2: pair (2,3) listed both ways; particle 1 touches two different walls
    #          -> 1 pair, 2 wall contacts: particle = 2*1/4, wall = 2/4
    i = np.array([0, 0, 2, 0, 0, 3, 3, 2, 1, 1])
    j = np.array([1, 1, 1, -1, -1, -2, 2, 3, -1, -2])
    offset = np.array([0, 6, 6, 10])
    res = ms.coordination_number(offset, i, j, 4)
    np.testing.assert_allclose(res.particle, [1.0, 0.0, 0.5])
    np.testing.assert_allclose(res.wall, [0.5, 0.0, 0.5])


def test_coordination_all_frames_empty():
    res = ms.coordination_number(np.zeros(3, int), np.zeros(0, int), np.zeros(0, int), 5)
    np.testing.assert_array_equal(res.particle, [0.0, 0.0])
    np.testing.assert_array_equal(res.wall, [0.0, 0.0])


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_coordination_matches_set_count(data):
    n = data.draw(st.integers(2, 6))
    frames = data.draw(
        st.lists(
            st.lists(
                st.tuples(st.integers(0, n - 1), st.integers(-3, n - 1)).filter(
                    lambda ij: ij[0] != ij[1]
                ),
                max_size=12,
            ),
            min_size=1,
            max_size=4,
        )
    )
    rows = [ij for frame in frames for ij in frame]
    i = np.array([a for a, _ in rows], dtype=int)
    j = np.array([b for _, b in rows], dtype=int)
    offset = np.cumsum([0] + [len(f) for f in frames])
    res = ms.coordination_number(offset, i, j, n)
    for f, frame in enumerate(frames):
        pairs = {frozenset((a, b)) for a, b in frame if b >= 0}
        walls = {(a, b) for a, b in frame if b < 0}
        assert res.particle[f] == pytest.approx(2 * len(pairs) / n)
        assert res.wall[f] == pytest.approx(len(walls) / n)


def test_coordination_bad_input():
    i, j = np.array([0, 1]), np.array([1, -1])
    with pytest.raises(ValueError, match="end at len"):
        ms.coordination_number(np.array([0, 1]), i, j, 2)
    with pytest.raises(ValueError, match="non-decreasing"):
        ms.coordination_number(np.array([0, 2, 1, 2]), i, j, 2)
    with pytest.raises(ValueError, match="i must hold"):
        ms.coordination_number(np.array([0, 2]), np.array([0, 5]), j, 2)
    with pytest.raises(ValueError, match="itself"):
        ms.coordination_number(np.array([0, 2]), i, np.array([0, -1]), 2)
    with pytest.raises(ValueError, match="same length"):
        ms.coordination_number(np.array([0, 2]), i, j[:1], 2)
    with pytest.raises(ValueError, match="n_particles"):
        ms.coordination_number(np.array([0, 2]), i, j, 0)


# --------------------------------------------------------------------------- energies


def test_translational_energy_by_hand():
    mass = np.array([2.0, 3.0])
    v = np.array([[[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]]])
    q = np.tile([1.0, 0.0, 0.0, 0.0], (1, 2, 1))
    et, er = ms.kinetic_energies(mass, v, np.zeros_like(v), q, np.ones((2, 3)))
    # 1/2 * 2 * 1 + 1/2 * 3 * 4
    np.testing.assert_allclose(et, [7.0])
    np.testing.assert_allclose(er, [0.0])


def test_rotational_energy_fixes_the_quaternion_convention():
    # 120 deg about (1,1,1) maps body x->y, y->z, z->x.  A world spin about x is then
    # a spin about body z: E = 1/2 I_3 w^2 (the inverse convention would give I_2).
    inertia = np.array([[1.0, 2.0, 3.0]])
    q = np.array([[[0.5, 0.5, 0.5, 0.5]]])
    w_world = np.array([[[4.0, 0.0, 0.0]]])
    _, er = ms.kinetic_energies(np.ones(1), np.zeros((1, 1, 3)), w_world, q, inertia)
    np.testing.assert_allclose(er, [0.5 * 3.0 * 16.0])


def test_rotational_energy_is_invariant_under_random_orientation():
    inertia = np.array([[1.0, 2.5, 4.0], [0.3, 0.3, 0.7], [2.0, 1.0, 0.5]]) * 1e-6
    w_body = np.array([[0.3, -1.2, 2.0], [5.0, 0.1, -0.4], [-2.0, 2.0, 1.0]])
    expected = 0.5 * np.sum(inertia * w_body**2)
    frames = 5
    rot = Rotation.random(frames * 3, random_state=42)
    q = rot.as_quat(scalar_first=True).reshape(frames, 3, 4)
    w_world = rot.apply(np.tile(w_body, (frames, 1))).reshape(frames, 3, 3)
    zeros = np.zeros((frames, 3, 3))
    mass = np.array([1.0, 2.0, 3.0])
    _, er = ms.kinetic_energies(mass, zeros, w_world, q, inertia)
    np.testing.assert_allclose(er, np.full(frames, expected), rtol=1e-12)
    # Quaternions a little off unit length do not scale the energy.
    _, er_scaled = ms.kinetic_energies(mass, zeros, w_world, 1.01 * q, inertia)
    np.testing.assert_allclose(er_scaled, er, rtol=1e-12)


def test_sphere_energy_without_inertia():
    mass = np.array([1e-3, 2e-3])
    radius = np.array([2e-3, 3e-3])
    w = np.array([[[0.0, 0.0, 10.0], [3.0, 4.0, 0.0]]])
    _, er = ms.kinetic_energies(mass, np.zeros_like(w), w, None, radius=radius)
    expected = 0.5 * 0.4 * (1e-3 * 4e-6 * 100.0 + 2e-3 * 9e-6 * 25.0)
    np.testing.assert_allclose(er, [expected], rtol=1e-12)
    with pytest.raises(ValueError, match="radius"):
        ms.kinetic_energies(mass, np.zeros_like(w), w, None)


def test_energy_bad_input():
    mass = np.ones(2)
    v = np.zeros((3, 2, 3))
    q = np.zeros((3, 2, 4))
    q[..., 0] = 1.0
    with pytest.raises(ValueError, match="velocity must have shape"):
        ms.kinetic_energies(np.ones(3), v, v, q, np.ones((3, 3)))
    with pytest.raises(ValueError, match="angular_velocity"):
        ms.kinetic_energies(mass, v, v[:2], q, np.ones((2, 3)))
    with pytest.raises(ValueError, match="inertia must have shape"):
        ms.kinetic_energies(mass, v, v, q, np.ones((3, 3)))
    with pytest.raises(ValueError, match="zero-length"):
        ms.kinetic_energies(mass, v, v, np.zeros_like(q), np.ones((2, 3)))
    with pytest.raises(ValueError, match="quaternion must have shape"):
        ms.kinetic_energies(mass, v, v, q[:1], np.ones((2, 3)))


def test_window_mean_of_linear_ramp():
    t = np.arange(101) / 10.0  # exact decimal frame times
    ramp = 3.0 + 2.0 * t
    # Frames 3.0 ... 7.0 inclusive, symmetric about 5.0: mean 3 + 2*5.
    assert ms.window_mean(t, ramp, 3.0, 7.0) == pytest.approx(13.0, rel=1e-14)
    # A window from 3.0 to 4.0 holds 11 frames whose mean time is 3.5.
    assert ms.window_mean(t, ramp, 3.0, 4.0) == pytest.approx(10.0, rel=1e-14)
    both = ms.window_mean(t, np.column_stack([ramp, -ramp]), 3.0, 7.0)
    np.testing.assert_allclose(both, [13.0, -13.0])
    with pytest.raises(ValueError, match="no frame"):
        ms.window_mean(t, ramp, 3.01, 3.09)
    with pytest.raises(ValueError, match="t0 <= t1"):
        ms.window_mean(t, ramp, 5.0, 4.0)
    with pytest.raises(ValueError, match="first axis"):
        ms.window_mean(t, ramp[:-1], 3.0, 7.0)


# --------------------------------------------------------------------------- force PDF


def test_force_pdf_of_exponential_forces():
    n = 200_000
    rng = np.random.default_rng(21)
    f = rng.exponential(1.0, n) * 0.37  # any force scale: only f/<f> matters
    with_junk = np.concatenate([f, np.zeros(500), -rng.random(500)])
    centres, density = ms.normal_force_pdf(with_junk, bins=30)
    # Zero and negative rows are excluded: the same answer as the clean forces.
    c_clean, d_clean = ms.normal_force_pdf(f, bins=30)
    np.testing.assert_array_equal(centres, c_clean)
    np.testing.assert_array_equal(density, d_clean)

    m = f.mean() / 0.37  # x = f/<f> has density m exp(-m x), m the sample mean of Exp(1)
    x = f / f.mean()
    edges = np.geomspace(x.min(), x.max(), 31)
    np.testing.assert_allclose(centres, np.sqrt(edges[:-1] * edges[1:]), rtol=1e-12)
    width = np.diff(edges)
    assert np.sum(density * width) == pytest.approx(1.0, rel=1e-12)

    prob = np.exp(-m * edges[:-1]) - np.exp(-m * edges[1:])
    populated = n * prob >= 200
    assert np.count_nonzero(populated) >= 10
    sigma = np.sqrt(n * prob * (1 - prob)) / (n * width)
    z = (density - prob / width)[populated] / sigma[populated]
    assert np.all(np.abs(z) < 5.0)
    # Against e^{-x} at the centres: the bin average differs from the centre value by
    # at most the density's slope (<= m^2) times the bin width.
    at_centre = m * np.exp(-m * centres)
    err = np.abs(density - at_centre)[populated]
    assert np.all(err <= 5.0 * sigma[populated] + m**2 * width[populated])


def test_force_pdf_with_range():
    f = np.random.default_rng(2).exponential(1.0, 50_000)
    centres, density = ms.normal_force_pdf(f, bins=20, range=(0.1, 10.0))
    edges = np.geomspace(0.1, 10.0, 21)
    np.testing.assert_allclose(centres, np.sqrt(edges[:-1] * edges[1:]))
    x = f / f.mean()
    inside = np.mean((x >= 0.1) & (x <= 10.0))
    assert np.sum(density * np.diff(edges)) == pytest.approx(inside, rel=1e-12)


def test_force_pdf_bad_input():
    with pytest.raises(ValueError, match="no positive"):
        ms.normal_force_pdf(np.array([0.0, -1.0]))
    with pytest.raises(ValueError, match="all positive forces are equal"):
        ms.normal_force_pdf(np.array([2.0, 2.0, 0.0]))
    with pytest.raises(ValueError, match="bins"):
        ms.normal_force_pdf(np.array([1.0, 2.0]), bins=0)
    with pytest.raises(ValueError, match="range"):
        ms.normal_force_pdf(np.array([1.0, 2.0]), range=(0.0, 2.0))
    with pytest.raises(ValueError, match="empty"):
        ms.normal_force_pdf(np.array([]))


# --------------------------------------------------------------------------- velocity field


def test_velocity_field_of_rigid_rotation():
    omega, vz, bins = 2.0, 0.05, 10
    pts = disk_points(200_000, seed=8, limit=R_DRUM)
    vel = np.column_stack([-omega * pts[:, 1], omega * pts[:, 0], np.full(len(pts), vz)])
    half = len(pts) // 2
    frames_p = np.stack([pts[:half], pts[half : 2 * half]])
    frames_v = np.stack([vel[:half], vel[half : 2 * half]])
    field = ms.velocity_field(frames_p, frames_v, R_DRUM, bins=bins)
    h = 2 * R_DRUM / bins
    np.testing.assert_allclose(field.x_edges, np.linspace(-R_DRUM, R_DRUM, bins + 1))
    np.testing.assert_allclose(field.y_edges, field.x_edges)
    assert field.mean_speed.shape == field.count.shape == (bins, bins)
    assert field.count.sum() == 2 * half

    xc = 0.5 * (field.x_edges[:-1] + field.x_edges[1:])
    rc = np.hypot(xc[:, None], xc[None, :])
    # |v| = sqrt((omega rho)^2 + vz^2) changes by at most omega per metre of rho, and
    # rho in a bin is within half a diagonal of the centre's.
    expected = np.hypot(omega * rc, vz)
    occupied = field.count > 0
    assert np.all(np.abs(field.mean_speed - expected)[occupied] <= omega * h / np.sqrt(2))
    # Bins whose nearest point lies outside the disk are empty and NaN; bins wholly
    # inside hold samples.
    near = np.hypot(np.clip(np.abs(xc) - h / 2, 0, None)[:, None],
                    np.clip(np.abs(xc) - h / 2, 0, None)[None, :])
    far = np.hypot(np.abs(xc)[:, None] + h / 2, np.abs(xc)[None, :] + h / 2)
    outside, inside = near >= R_DRUM, far <= R_DRUM
    assert np.any(outside) and np.any(inside)
    assert np.all(field.count[outside] == 0) and np.all(np.isnan(field.mean_speed[outside]))
    assert np.all(field.count[inside] > 0) and np.all(np.isfinite(field.mean_speed[inside]))
    assert np.array_equal(np.isnan(field.mean_speed), field.count == 0)


def test_velocity_field_averages_frames_and_accepts_one_frame():
    pos = np.array([[0.01, 0.01, 0.0], [-0.05, 0.02, 0.0]])
    slow = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 2.0]])
    fast = 3.0 * slow
    field = ms.velocity_field(np.stack([pos, pos]), np.stack([slow, fast]), 0.1, bins=4)
    single = ms.velocity_field(pos, slow, 0.1, bins=4)
    # Bins are half-open [lo, hi): x = -0.05 is the left edge of bin 1.
    ix = np.searchsorted(field.x_edges, pos[:, 0], side="right") - 1
    iy = np.searchsorted(field.y_edges, pos[:, 1], side="right") - 1
    assert ix.tolist() == [2, 1] and iy.tolist() == [2, 2]
    np.testing.assert_allclose(field.mean_speed[ix, iy], [2.0, 4.0])
    np.testing.assert_allclose(single.mean_speed[ix, iy], [1.0, 2.0])
    assert field.count[ix, iy].tolist() == [2, 2] and single.count.sum() == 2
    with pytest.raises(ValueError, match="same shape"):
        ms.velocity_field(pos, np.stack([slow, fast]), 0.1)
    with pytest.raises(ValueError, match="bins"):
        ms.velocity_field(pos, slow, 0.1, bins=0)
