"""The offline continuation between two rod anchors (online/rod_stride.py, ``process --stride K``)."""
import numpy as np

from contwrench_ros.online.rod_stride import _between, _second_order


def _quadratic(rng, m):
    """A wrench (6,) quadratic in the state x (m,): W(x) = c + B x + 0.5 [x^T H_i x]_i, and its Jacobian."""
    c, B = rng.normal(size=6), rng.normal(size=(6, m))
    H = rng.normal(size=(6, m, m))
    H = H + np.swapaxes(H, 1, 2)
    return (lambda x: c + B @ x + 0.5 * np.einsum("i,kij,j->k", x, H, x)), (lambda x: B + np.einsum("kij,j->ki", H, x))


def test_between_two_anchors_is_exact_for_a_wrench_quadratic_along_their_segment():
    """The curvature term along the segment (H u ~ G_b - G_a) makes each side's answer exact there."""
    rng = np.random.default_rng(1)
    W, G = _quadratic(rng, 15)
    xa, xb = rng.normal(size=15), rng.normal(size=15)
    a, b = (xa, G(xa), W(xa)), (xb, G(xb), W(xb))
    for t in (0.0, 0.1, 0.5, 0.9, 1.0):
        x = xa + t * (xb - xa)
        scale = np.abs(W(x)).max() + 1.0
        assert np.abs(_between(x, a, b) - W(x)).max() < 1e-12 * scale * 100


def test_between_weighs_the_nearer_anchor_more():
    """At an anchor the answer is that anchor's own wrench; off the segment (where neither side is exact)
    the weights are the other side's distance."""
    rng = np.random.default_rng(2)
    W, G = _quadratic(rng, 4)
    xa, xb = rng.normal(size=4), rng.normal(size=4)
    a, b = (xa, G(xa), W(xa)), (xb, G(xb), W(xb))
    assert np.allclose(_between(xa, a, b), W(xa), rtol=0, atol=1e-12)
    assert np.allclose(_between(xb, a, b), W(xb), rtol=0, atol=1e-12)
    off = xa + 0.2 * (xb - xa) + 0.05 * rng.normal(size=4)
    (Wa, da), (Wb, db) = _second_order(off, a, b), _second_order(off, b, a)
    assert da < db
    blend = _between(off, a, b)
    assert np.allclose(blend, (db * Wa + da * Wb) / (da + db), rtol=0, atol=1e-12)
    # a convex combination: never worse than the worse side
    assert np.linalg.norm(blend - W(off)) <= max(np.linalg.norm(Wa - W(off)), np.linalg.norm(Wb - W(off))) + 1e-12
