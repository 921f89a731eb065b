"""Tests of pitrepro.search (Sec. IV): coefficients, TT path, controller, baselines and the Fig. 4 comparison."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
import teneva
from scipy.linalg import hadamard

from pitrepro.search import (
    METHODS,
    ErgodicController,
    GaussianMixture,
    default_bounds,
    ergodic_metric,
    ergodic_metric_curve,
    evaluate,
    fig4_setting,
    first_hit_times,
    gmm_coefficients,
    sampling_trajectory,
    sign_reflections,
    spiral_trajectory,
    trajectory_coefficients,
)
from pitrepro.search import tt as tt_module
from pitrepro.search.ergodic import entry_point, fold_into, interior_bounds
from pitrepro.search.tt import tt_coefficients


def random_gmm(d, m, seed, spread=0.03):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(m, d, d)) * spread
    cov = A @ A.transpose(0, 2, 1) + 0.004 * np.eye(d)
    w = rng.uniform(0.5, 1.5, m)
    return GaussianMixture(w / w.sum(), rng.uniform(0.2, 0.8, (m, d)), cov)


# --- GaussianMixture -------------------------------------------------------------------------------------------


def test_gmm_pdf_integrates_and_sample_moments():
    g = random_gmm(2, 3, 0)
    b = default_bounds(g)
    xs = np.linspace(b[0, 0], b[1, 0], 300)
    ys = np.linspace(b[0, 1], b[1, 1], 300)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    vals = g.pdf(np.stack([X.ravel(), Y.ravel()], axis=1))
    assert abs(vals.sum() * (xs[1] - xs[0]) * (ys[1] - ys[0]) - 1.0) < 2e-3
    s = g.sample(np.random.default_rng(1), 200_000)
    assert np.allclose(s.mean(axis=0), g.mean(), atol=3e-3)
    assert np.allclose(np.cov(s.T), g.covariance(), atol=2e-3)


def test_gmm_transformed_moves_the_density_rigidly():
    g = random_gmm(3, 2, 2)
    angle = 0.7
    T = np.eye(4)
    T[:3, :3] = [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    T[:3, 3] = [0.1, -0.2, 0.3]
    h = g.transformed(T)
    x = g.sample(np.random.default_rng(0), 50)
    moved = x @ T[:3, :3].T + T[:3, 3]
    assert np.allclose(h.pdf(moved), g.pdf(x))
    g6 = random_gmm(6, 2, 3)
    h6 = g6.transformed(T, orientation="object")  # object-frame angles: left alone (tests/test_gmm.py has d = 6)
    assert np.allclose(h6.means[:, 3:], g6.means[:, 3:])
    with pytest.raises(ValueError, match="rotation"):
        g.transformed(np.diag([2.0, 1, 1, 1]))


@pytest.mark.parametrize(
    "weights, means, covs, match",
    [
        ([0.5, 0.4], [[0, 0], [1, 1]], [np.eye(2)] * 2, "sum to 1"),
        ([1.0], [[0, 0]], [[[1, 2], [2, 1]]], "positive definite"),
        ([1.0], [[0, 0]], [[[1, 0.5], [0.1, 1]]], "symmetric"),
        ([0.5, 0.5], [[0, 0]], [np.eye(2)] * 2, "means"),
        ([1.0], [[0, 0]], [np.eye(3)], "covariances"),
        ([1.0], [[0, np.nan]], [np.eye(2)], "NaN"),
        ([1.0], [np.zeros(7)], [np.eye(7)], "1..6"),
    ],
)
def test_gmm_rejects_bad_parameters(weights, means, covs, match):
    with pytest.raises(ValueError, match=match):
        GaussianMixture(weights, means, covs)


# --- coefficients --------------------------------------------------------------------------------------------


def monte_carlo_coefficients(g, bounds, K, n, seed):
    x = g.sample(np.random.default_rng(seed), n)
    return trajectory_coefficients(x, bounds, K, chunk=4096)  # mean of f_k over samples = E_p[f_k]


@pytest.mark.parametrize("d, K", [(2, 8), (4, 5)])
def test_closed_form_coefficients_match_monte_carlo(d, K):
    g = random_gmm(d, 3, 10 + d, spread=0.06)
    b = default_bounds(g)
    phi = gmm_coefficients(g, b, K)
    mc = monte_carlo_coefficients(g, b, K, 400_000, 0)
    assert np.abs(phi - mc).max() <= 0.01 * np.abs(phi).max()


def test_hadamard_sign_shortcut_is_wrong_in_4d():
    """The first d rows of a Hadamard matrix give all sign vectors for d <= 3 only; d = 4 misses half of them."""
    for d in (2, 3):
        assert {tuple(r) for r in hadamard(2 ** (d - 1))[:d].T} == {tuple(r) for r in sign_reflections(d)}
    g = random_gmm(4, 2, 5, spread=0.06)
    b = default_bounds(g)
    mc = monte_carlo_coefficients(g, b, 4, 200_000, 1)
    wrong = gmm_coefficients(g, b, 4, signs=hadamard(8)[:4].T)
    assert np.abs(wrong - mc).max() > 0.05 * np.abs(mc).max()
    assert sign_reflections(6).shape == (32, 6) and len({tuple(r) for r in sign_reflections(6)}) == 32


@pytest.mark.parametrize("d, K", [(4, 6), pytest.param(6, 4, marks=pytest.mark.slow)])  # 6-D: 4096 coefficients
def test_dense_and_tt_coefficients_agree(d, K):
    g = random_gmm(d, 3, 20 + d)
    b = default_bounds(g)
    dense = gmm_coefficients(g, b, K)
    tt = teneva.full(tt_coefficients(g, b, K))
    assert np.linalg.norm(tt - dense) <= 0.02 * np.linalg.norm(dense)


def test_coefficients_reject_bad_input():
    g = random_gmm(2, 2, 0)
    with pytest.raises(ValueError, match="lower < upper"):
        gmm_coefficients(g, [[0, 1], [1, 0.5]], 5)
    with pytest.raises(ValueError, match="shape"):
        gmm_coefficients(g, np.zeros((2, 3)), 5)
    with pytest.raises(ValueError, match="n_basis"):
        gmm_coefficients(g, default_bounds(g), 1)
    with pytest.raises(ValueError, match=r"\(T, 2\)"):
        ergodic_metric(np.zeros((10, 3)), g, default_bounds(g), 5)


# --- controller ----------------------------------------------------------------------------------------------


def test_controller_speed_bounds_and_bad_input():
    g = random_gmm(3, 2, 1)
    b = default_bounds(g)
    c = ErgodicController(g, b, n_basis=6, max_speed=0.7, dt=0.05)
    x = b[0] + 1e-3  # start in a corner with a large step so that the walls are hit
    for _ in range(400):
        u = c.step(x)
        assert np.linalg.norm(u) <= 0.7 + 1e-12
        x = x + u * 0.05
        assert np.all(x >= b[0] - 1e-12) and np.all(x <= b[1] + 1e-12)
    assert c.trajectory.shape == (400, 3)
    for kwargs, match in [({"max_speed": 0}, "max_speed"), ({"n_basis": 1}, "n_basis"), ({"dt": -1}, "dt"),
                          ({"bounds": [[0, 0, 0], [1, 1, 0]]}, "lower < upper"), ({"method": "x"}, "method")]:
        with pytest.raises(ValueError, match=match):
            ErgodicController(g, **kwargs)
    with pytest.raises(ValueError, match="outside"):
        c.gradient(b[1] + 1.0)
    with pytest.raises(ValueError, match="shape"):
        c.step(np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        c.step(np.array([0.5, np.nan, 0.5]))
    for margin in (0.0, 0.5, np.nan):
        with pytest.raises(ValueError, match="wall_margin"):
            ErgodicController(g, wall_margin=margin)


def test_ergodic_metric_decreases_and_beats_sampling():
    s = fig4_setting()
    g, K = s.distribution, 8
    b = default_bounds(g)
    n = 3000
    path = ErgodicController(g, b, n_basis=K, max_speed=s.max_speed, dt=s.dt).run(g.mean(), n)
    eps = np.array([ergodic_metric(path[:m], g, b, K) for m in (n // 16, n // 8, n // 4, n // 2, n)])
    assert np.all(np.diff(eps) < 0)  # decreasing over time (at doubling lengths)
    assert eps[-1] < 0.2 * eps[0]
    sampled = sampling_trajectory(g, g.mean(), n, s.max_speed, s.dt, np.random.default_rng(0), b)
    assert sampled.shape == path.shape
    assert eps[-1] < ergodic_metric(sampled, g, b, K)


def test_tt_step_kernels_match_the_reference_contractions():
    rng = np.random.default_rng(3)
    d, K = 5, 6
    S = teneva.rand([K] * d, 7, seed=1)
    lam = tt_module.lambda_train(d, K)
    a, da = rng.normal(size=(d, K)), rng.normal(size=(d, K))
    pairs = np.stack([a, da], axis=1)
    ref = tt_module.contract_weighted_gradient(S, lam, a, da)
    assert np.allclose(tt_module.hadamard_gradient(S, lam, pairs), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    Y = rng.normal(size=(9, d, K))
    ref = tt_module.contract_gradient(lam, Y * a, Y * da).sum(axis=0)
    assert np.allclose(tt_module.kernel_gradient(tt_module._pad_cores(lam), Y, pairs), ref, rtol=1e-12)
    mats = [np.ascontiguousarray(G.transpose(1, 0, 2)).reshape(K, -1) for G in S]
    ref = tt_module.contract_gradient(S, a[None], da[None])[0]
    assert np.allclose(tt_module.train_gradient(mats, [(G.shape[0], G.shape[2]) for G in S], pairs), ref, rtol=1e-12)
    X = teneva.add(S, tt_module._cp_train(Y))  # rank 16, rounded to tolerance 1e-3 / cap 8 as teneva does
    steps = tt_module.tt_round_steps(X, 1e-3, 8)
    n_pieces = 0
    try:
        while True:
            next(steps)
            n_pieces += 1
    except StopIteration as done:
        Z = done.value
    assert n_pieces == 2 * (d - 1)
    Zt = teneva.truncate(X, 1e-3, 8)
    assert [G.shape for G in Z] == [G.shape for G in Zt]
    assert np.linalg.norm(teneva.full(Z) - teneva.full(Zt)) <= 1e-6 * np.linalg.norm(teneva.full(Zt))


@pytest.mark.slow
def test_tt_controller_follows_dense_controller_in_4d():
    g = random_gmm(4, 3, 7)
    b = default_bounds(g)
    dense = ErgodicController(g, b, n_basis=5, max_speed=0.5, dt=0.01, method="dense")
    tt = ErgodicController(g, b, n_basis=5, max_speed=0.5, dt=0.01, method="tt")
    x = g.mean()
    for _ in range(60):  # same visited points in both: the gradients must agree
        u = dense.step(x)
        ut = tt.step(x)
        x = np.clip(x + u * 0.01, b[0], b[1])
    assert np.allclose(ut, u, atol=1e-2 * 0.5)
    Bd, Bt = dense.gradient(x), tt.gradient(x)
    assert np.linalg.norm(Bt - Bd) <= 1e-2 * np.linalg.norm(Bd)
    path = ErgodicController(g, b, n_basis=5, max_speed=0.5, dt=0.01, method="tt").run(g.mean(), 600)
    _, eps = ergodic_metric_curve(path, g, b, 5, n_points=6)
    assert eps[-1] < 0.3 * eps[0]
    Bt = tt.gradient(x)
    gap = entry_point(b[0] - 0.1, b) - (b[0] - 0.1)
    assert np.allclose(tt.step(b[0] - 0.1), 0.5 * gap / np.linalg.norm(gap))  # the start rule on the TT path
    assert np.array_equal(tt.gradient(x), Bt)  # nothing recorded outside the interior


# --- baselines and evaluation --------------------------------------------------------------------------------


def test_baselines_move_at_the_speed_limit():
    s = fig4_setting()
    g = s.distribution
    step = s.max_speed * s.dt
    for path in (sampling_trajectory(g, g.mean(), 500, s.max_speed, s.dt, np.random.default_rng(3)),
                 spiral_trajectory(g, s.target_radius, g.mean(), 500, s.max_speed, s.dt)):
        seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
        assert np.all(seg <= step + 1e-12) and np.median(seg) > 0.95 * step


def test_first_hit_time_of_a_straight_line():
    path = np.stack([np.linspace(0, 1, 11), np.zeros(11)], axis=1)  # x = t at dt = 0.1
    t = first_hit_times(path, 0.1, np.array([[0.5, 0.05], [0.5, 0.5], [0.0, 0.0]]), 0.1)
    assert t[0] == pytest.approx(0.5 - np.sqrt(0.1**2 - 0.05**2))
    assert np.isnan(t[1]) and t[2] == 0.0


def test_evaluate_is_seeded_and_validates():
    s = fig4_setting()
    kw = dict(max_speed=s.max_speed, dt=s.dt)
    r1 = evaluate("sampling", s.distribution, s.target_radius, 20, 5.0, 3, **kw)
    r2 = evaluate("sampling", s.distribution, s.target_radius, 20, 5.0, 3, **kw)
    assert np.array_equal(r1.times, r2.times, equal_nan=True)
    assert np.all(np.isnan(r1.times) | (r1.times <= 5.0))
    with pytest.raises(ValueError, match="method"):
        evaluate("random", s.distribution, 0.03, 10, 5.0, 0)
    with pytest.raises(ValueError, match="target_radius"):
        evaluate("spiral", s.distribution, -1.0, 10, 5.0, 0)


@pytest.mark.slow
def test_fig4_ergodic_search_beats_sampling_and_spiral():
    """Fig. 4 setting, 1000 seeded trials per method, same targets, speed and budget for all three methods.

    Ergodic search finds more targets than both baselines and has the shorter median over all trials (failures
    counted as never) and the shorter mean with failures counted as t_max.  The median over the *successful*
    trials alone does not follow the paper: spiral search is fastest there (it only ever finds targets near the
    mean); the notebook prints the numbers.
    """
    s = fig4_setting()
    res = {m: evaluate(m, s.distribution, s.target_radius, 1000, s.t_max, 2026, max_speed=s.max_speed, dt=s.dt,
                       n_basis=s.n_basis) for m in METHODS}
    assert np.array_equal(res["ergodic"].targets, res["sampling"].targets)
    erg, smp, spi = res["ergodic"], res["sampling"], res["spiral"]
    assert erg.success_rate > smp.success_rate + 0.05 and erg.success_rate > spi.success_rate + 0.05
    assert erg.median_time_all < smp.median_time_all and erg.median_time_all < spi.median_time_all
    assert erg.mean_time_capped < smp.mean_time_capped and erg.mean_time_capped < spi.mean_time_capped
    assert spi.median_time < erg.median_time  # the paper's "faster" does not hold over successes alone


def test_review_fixes_in_place_updates_hopeless_sampling_and_bad_dt():
    gmm = GaussianMixture([1.0], [[0.5, 0.5]], [np.eye(2) * 0.01])
    controller = ErgodicController(gmm, [[0.0, 0.0], [1.0, 1.0]], n_basis=6, max_speed=0.5, dt=0.01)
    x = np.array([0.3, 0.6])
    for _ in range(5):  # the caller updates its own array in place
        x += controller.step(x) * 0.01
    assert len(np.unique(controller.trajectory, axis=0)) == 5
    far = GaussianMixture([1.0], [[5.0, 5.0]], [np.eye(2) * 0.01])
    with pytest.raises(ValueError, match="no mass inside bounds"):
        sampling_trajectory(far, [1.0, 1.0], 100, 0.5, 0.01, np.random.default_rng(0), bounds=[[0, 0], [1, 1]])
    with pytest.raises(ValueError, match="dt must be positive"):
        evaluate("sampling", gmm, 0.05, 10, 1.0, seed=0, dt=0.0)


# --- start rule: starts on a face or outside the box -----------------------------------------------------------


def test_fold_into_reflects_at_the_faces():
    lo, hi = np.array([0.0, -1.0]), np.array([1.0, 1.0])
    x = np.array([[0.3, 0.5], [-0.2, 1.5], [1.25, -1.5], [2.5, 4.0]])
    assert np.allclose(fold_into(x, lo, hi), [[0.3, 0.5], [0.2, 0.5], [0.75, -0.5], [0.5, 0.0]])
    y = np.random.default_rng(0).uniform(-5, 5, (200, 2))  # 1-Lipschitz: a reflected step is never longer
    z = np.random.default_rng(1).uniform(0, 1, (200, 2)) * (hi - lo) + lo
    assert np.all(np.linalg.norm(fold_into(y, lo, hi) - z, axis=1) <= np.linalg.norm(y - z, axis=1) + 1e-12)


def test_step_from_outside_is_the_entry_leg_and_records_no_coverage():
    g = random_gmm(2, 3, 4)
    b = default_bounds(g)
    c = ErgodicController(g, b, n_basis=6, max_speed=0.5, dt=0.01)
    inner = interior_bounds(b, c.wall_margin)
    assert np.allclose(c.interior, inner) and np.all(inner[0] > b[0]) and np.all(inner[1] < b[1])
    x0 = np.array([b[0, 0] - 0.3, g.mean()[1]])  # outside the lower x face
    probe = g.mean()
    before = c.gradient(probe)
    u = c.step(x0)
    assert np.allclose(u, [0.5, 0.0])  # straight in along +x at the speed limit
    assert np.array_equal(c.gradient(probe), before)  # S_k untouched outside the interior
    path = c.run(x0, 200)
    assert np.array_equal(path[0], x0)  # the caller's start is never moved
    n_in = int(np.ceil((entry_point(x0, b)[0] - x0[0]) / (0.5 * 0.01)))
    assert np.allclose(path[n_in], entry_point(x0, b)) and not c.inside(path[n_in - 1])
    assert np.allclose(np.diff(path[:n_in], axis=0), [0.005, 0.0])
    assert all(c.inside(p) for p in path[n_in:])
    on_face = np.array([b[0, 0], g.mean()[1]])  # on the face: B has no normal component there
    assert ErgodicController(g, b, n_basis=6, max_speed=0.5, dt=0.01).step(on_face)[0] > 0


@pytest.mark.slow
def test_start_rule_table_face_and_outside_starts_search_like_inside_starts():
    """The start-rule table on the Fig. 4 mixture (300 targets, 60 s): success from the lower x face and from 0.1
    outside it within 0.03 of the success from just inside, for all three methods, with the time to get in
    counted (no target is found before the straight-line travel time from the caller's start)."""
    s = fig4_setting()
    g = s.distribution
    b = default_bounds(g)
    mu = g.mean()
    inner = interior_bounds(b)
    starts = {"inside": np.r_[inner[0, 0] + 1e-3, mu[1:]], "just inside the box": np.r_[b[0, 0] + 1e-3, mu[1:]],
              "face": np.r_[b[0, 0], mu[1:]], "outside": np.r_[b[0, 0] - 0.1, mu[1:]]}
    for method in METHODS:
        res = {k: evaluate(method, g, s.target_radius, 300, s.t_max, 2026, max_speed=s.max_speed, dt=s.dt,
                           start=x0) for k, x0 in starts.items()}
        ref = res["inside"].success_rate
        if method == "ergodic":
            assert ref > 0.4  # the face and outside starts gave 0.00 before the start rule
        for k, x0 in starts.items():
            r = res[k]
            assert abs(r.success_rate - ref) <= 0.03, (method, k, r.success_rate, ref)
            assert np.array_equal(r.example_path[0], x0)
            gap = np.linalg.norm(entry_point(x0, b) - x0)
            assert r.entry_time == pytest.approx(gap / s.max_speed)
            found = np.isfinite(r.times)
            reach = (np.linalg.norm(r.targets - x0, axis=1) - s.target_radius) / s.max_speed
            assert np.all(r.times[found] >= reach[found] - 1e-9)
        assert res["outside"].entry_time > 0.2  # 0.1 outside plus the wall margin, at 0.5 per second


def test_baselines_share_the_start_rule():
    """From a start outside the box, sampling and spiral search first go straight to the same entry point at the
    speed limit, like the ergodic controller; the start itself is the first sample."""
    s = fig4_setting()
    g = s.distribution
    b = default_bounds(g)
    x0 = b[1] + np.array([0.1, -0.3, 0.05])  # outside the upper x and z faces
    entry = entry_point(x0, b)
    step = s.max_speed * s.dt
    n_in = np.linalg.norm(entry - x0) / step  # steps of the entry leg
    ergodic = ErgodicController(g, b, max_speed=s.max_speed, dt=s.dt).run(x0, 300)
    for path in (ergodic, sampling_trajectory(g, x0, 300, s.max_speed, s.dt, np.random.default_rng(5), b),
                 spiral_trajectory(g, s.target_radius, x0, 300, s.max_speed, s.dt, b)):
        assert np.array_equal(path[0], x0)
        leg = path[:int(np.floor(n_in)) + 1]
        along = (leg - x0) @ (entry - x0) / np.linalg.norm(entry - x0)
        assert np.allclose(along, step * np.arange(leg.shape[0]))  # straight at the speed limit
        assert np.allclose(leg, x0 + along[:, None] * (entry - x0) / np.linalg.norm(entry - x0))
        k = int(np.ceil(n_in))
        assert np.linalg.norm(path[k] - entry) <= step + 1e-12  # at the entry point within one step


@st.composite
def search_case(draw):
    d = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**16))
    frac = np.array(draw(st.lists(st.floats(-0.25, 1.25), min_size=d, max_size=d)))
    snap = draw(st.sampled_from(["none", "face", "corner"]))
    axis, side = draw(st.integers(0, d - 1)), draw(st.integers(0, 1))
    return d, seed, frac, snap, axis, side


@settings(max_examples=30, deadline=None, derandomize=True, database=None)
@given(search_case())
@pytest.mark.slow
def test_searcher_leaves_every_face_it_touches(case):
    """Random mixtures, random starts in and around the box (some exactly on a face or a corner): after the entry
    leg the path never leaves the interior, never lies on a face of the box, and no spell within 3 % (of the
    side) of any face lasts over 2 s of the 15 s run."""
    d, seed, frac, snap, axis, side = case
    g = random_gmm(d, 2 + seed % 5, seed)
    b = default_bounds(g)
    x0 = b[0] + frac * (b[1] - b[0])
    if snap == "face":
        x0[axis] = b[side, axis]
    elif snap == "corner":
        x0 = b[(np.arange(d) + side) % 2, np.arange(d)]
    c = ErgodicController(g, b, n_basis=8 if d < 4 else 5, max_speed=0.5, dt=0.01)
    path = c.run(x0, 1500)
    assert np.array_equal(path[0], x0)
    inside = np.array([c.inside(p) for p in path])
    entered = int(np.argmax(inside))
    assert inside[entered:].all()
    after = path[entered:]
    assert np.all(after > b[0]) and np.all(after < b[1])
    rel = np.concatenate([after - b[0], b[1] - after], axis=1) / np.tile(b[1] - b[0], 2)  # (T, 2d)
    for face in range(2 * d):
        near = np.r_[0, (rel[:, face] < 0.03).astype(int), 0]
        edges = np.flatnonzero(np.diff(near))
        spells = edges[1::2] - edges[::2]  # lengths of runs of consecutive samples near this face
        assert spells.size == 0 or spells.max() * c.dt <= 2.0, (face, spells.max())
