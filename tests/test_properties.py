"""Property tests (hypothesis) of the quaternion maps and of the invariance of the representation.

The strategies reach the cases fixed samples rarely hit: exact zeros and half turns (``w = 0``), tiny and
subnormal components, quaternions far from unit norm before normalisation, per-sample sign flips, rigid motions by
exactly a half turn. Runs are derandomized (the same examples every run); ``PITREPRO_FUZZ_EXAMPLES=N`` runs ``N``
random examples per test instead.
"""

import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import assert_quaternions_close, random_invariances
from pitrepro import quaternion as Q
from pitrepro.representation import decode, encode

_EXAMPLES = int(os.environ.get("PITREPRO_FUZZ_EXAMPLES", "0"))
PROPERTY = settings(derandomize=not _EXAMPLES, database=None, deadline=None, max_examples=_EXAMPLES or 300,
                    suppress_health_check=[HealthCheck.too_slow])

# components: generic values, exact zeros and ones, tiny and subnormal magnitudes
_component = st.one_of(
    st.floats(-1.0, 1.0),
    st.sampled_from([0.0, -0.0, 1.0, -1.0]),
    st.floats(-1e-150, 1e-150),
)


@st.composite
def unit_quaternions(draw):
    """Unit quaternions (w, x, y, z), both hemispheres, including w = 0, axis-aligned and tiny-angle ones."""
    q = np.array(draw(st.tuples(_component, _component, _component, _component)))
    norm = np.linalg.norm(q)
    if not norm > 1e-3:
        q = np.array([0.0, 0.0, 0.0, 0.0])
        q[draw(st.integers(0, 3))] = draw(st.sampled_from([1.0, -1.0]))
        return q
    return q / norm


@st.composite
def half_ball_vectors(draw, radius=np.pi / 2 * (1 - 1e-9)):
    """Vectors v with |v| < radius (the image of log), including tiny and subnormal ones."""
    v = np.array(draw(st.tuples(_component, _component, _component)))
    norm = np.linalg.norm(v)
    if norm > 0:
        v = v / norm * min(norm, 1.0) * draw(st.floats(0.0, radius))
    return v


vectors = st.tuples(*[st.floats(-1e6, 1e6)] * 3).map(np.array)


@PROPERTY
@given(v=half_ball_vectors())
def test_log_inverts_exp_in_the_half_ball(v):
    q = Q.exp(v)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-15
    np.testing.assert_allclose(Q.log(q), v, rtol=1e-12, atol=1e-300)


@PROPERTY
@given(q=unit_quaternions())
def test_exp_inverts_log_up_to_sign(q):
    v = Q.log(q)
    assert np.linalg.norm(v) <= np.pi / 2 + 1e-15
    assert_quaternions_close(Q.exp(v), q, atol=1e-15)


@PROPERTY
@given(q=unit_quaternions())
def test_log_of_q_and_minus_q_is_the_same_vector(q):
    np.testing.assert_array_equal(Q.log(q), Q.log(-q))
    np.testing.assert_array_equal(Q.canonical(q), Q.canonical(-q))


@PROPERTY
@given(a=unit_quaternions(), b=unit_quaternions(), c=unit_quaternions())
def test_multiply_is_associative_and_conjugate_is_the_inverse(a, b, c):
    np.testing.assert_allclose(Q.multiply(Q.multiply(a, b), c), Q.multiply(a, Q.multiply(b, c)), atol=1e-15)
    np.testing.assert_allclose(Q.multiply(a, Q.conjugate(a)), [1.0, 0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(Q.multiply(Q.conjugate(a), a), [1.0, 0.0, 0.0, 0.0], atol=1e-15)
    # the product of unit quaternions is a unit quaternion; its conjugate is the reversed product of conjugates
    assert abs(np.linalg.norm(Q.multiply(a, b)) - 1.0) < 1e-15
    np.testing.assert_allclose(Q.conjugate(Q.multiply(a, b)), Q.multiply(Q.conjugate(b), Q.conjugate(a)),
                               atol=1e-15)


@PROPERTY
@given(q=unit_quaternions(), v=vectors, u=vectors)
def test_rotate_preserves_norms_and_angles_and_matches_the_matrix(q, v, u):
    scale = max(np.abs(v).max(), np.abs(u).max(), 1.0)
    rv, ru = Q.rotate(q, v), Q.rotate(q, u)
    np.testing.assert_allclose(np.linalg.norm(rv), np.linalg.norm(v), rtol=1e-14, atol=1e-14 * scale)
    np.testing.assert_allclose(rv @ ru, v @ u, rtol=1e-12, atol=1e-13 * scale**2)
    np.testing.assert_allclose(rv, Q.matrix_from_quaternion(q) @ v, atol=1e-14 * scale)
    np.testing.assert_array_equal(Q.rotate(-q, v), rv)


@PROPERTY
@given(q=unit_quaternions())
def test_matrix_and_back_is_the_same_rotation(q):
    R = Q.matrix_from_quaternion(q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert abs(np.linalg.det(R) - 1.0) < 1e-14
    assert_quaternions_close(Q.quaternion_from_matrix(R), q, atol=1e-15)


@PROPERTY
@given(q=unit_quaternions(), scale=st.one_of(st.floats(1e-300, 1e-3), st.floats(1e3, 1e300)))
def test_normalize_is_scale_invariant(q, scale):
    np.testing.assert_allclose(Q.normalize(scale * q), q, atol=1e-15)


@PROPERTY
@given(v=vectors.map(lambda v: v * 1e300))
def test_exp_of_any_finite_vector_is_a_unit_quaternion(v):
    q = Q.exp(v)
    assert np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-12


@PROPERTY
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(3, 300),
    g=unit_quaternions(),
    translation=st.tuples(*[st.floats(-10.0, 10.0)] * 3).map(np.array),
    flips=st.integers(0, 2**32 - 1),
)
def test_encode_is_invariant_to_rigid_motions_and_quaternion_signs(seed, n, g, translation, flips):
    """ν, ω and the phase of a demonstration moved by any rigid motion (half turns included), with the sign of
    every moved quaternion chosen at random, equal those of the original to rounding."""
    dt = 1e-3
    rng = np.random.default_rng(seed)
    nu, omega = random_invariances(rng, n - 1, dt)
    p, q = decode(rng.normal(size=3), Q.random(rng), nu, omega, dt)
    moved_p = Q.rotate(g, p) + translation
    moved_q = Q.multiply(g, q)
    moved_q *= np.where(np.random.default_rng(flips).random(n) < 0.5, -1.0, 1.0)[:, None]
    a, b = encode(p, q, dt), encode(moved_p, moved_q, dt)
    np.testing.assert_allclose(b.nu, a.nu, atol=1e-9)
    np.testing.assert_allclose(b.omega, a.omega, atol=1e-9)
    np.testing.assert_allclose(b.s, a.s, atol=1e-12)
