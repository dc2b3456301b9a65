"""The extractor's per-component row arithmetic (pygrind.energy.extract.vec) gives the bits of the
numpy expressions it replaces, signed zeros, denormals and NaN rows included (not checked: the sign of
the NaN where two different NaNs meet, e.g. inf * 0 with a NaN; the extractor's rows have no
infinities)."""
import numpy as np
import pytest

from pygrind.energy.extract.vec import (any_nonzero, columns, cross3, interleave, divide, dot3, gather, norm, norm2, outer, scale, sub_scaled,
                                        sum3, take_rows, where_rows)


def _rows(rng, n, specials=True):
    a = rng.standard_normal((n, 3)) * 10.0 ** rng.integers(-200, 200, (n, 3))
    if specials and n:
        pick = rng.integers(0, 9, (n, 3))
        a = np.where(pick == 0, 0.0, a)
        a = np.where(pick == 1, -0.0, a)
        a = np.where(pick == 2, 5e-324 * rng.integers(-3, 4, (n, 3)), a)
        a[rng.integers(0, n), rng.integers(0, 3)] = np.nan
    return a


def _same(x, y):
    assert x.shape == y.shape
    assert x.tobytes() == y.tobytes()


@pytest.mark.parametrize("seed", range(4))
def test_dot_norm_cross_bitwise(seed):
    rng = np.random.default_rng(seed)
    with np.errstate(all="ignore"):
        for n in (0, 1, 2, 7, 1000):
            a, b = _rows(rng, n), _rows(rng, n)
            _same(dot3(a, b), (a * b).sum(axis=1))
            _same(norm2(a), (a ** 2).sum(axis=1))
            _same(norm(a), np.sqrt((a ** 2).sum(axis=1)))
            _same(cross3(a, b), np.cross(a, b))
            _same(any_nonzero(a), np.any(a != 0, axis=1))
            _same(sum3(a), a.sum(axis=1))
            s, mask = _rows(rng, n)[:, 0], rng.random(n) < 0.5
            _same(scale(s, a), s[:, None] * a)
            _same(scale(2.5, a), 2.5 * a)
            _same(divide(a, s), a / s[:, None])
            _same(sub_scaled(a, s, b), a - s[:, None] * b)
            _same(where_rows(mask, a, b), np.where(mask[:, None], a, b))
            _same(where_rows(mask, a, 0.0), np.where(mask[:, None], a, 0.0))
            _same(where_rows(mask, 1.0, b), np.where(mask[:, None], 1.0, b))
            w = _rows(rng, 1)[0]
            _same(cross3(w[None, :], a), np.cross(w[None, :], a))
            _same(cross3(a, w), np.cross(a, w))
            _same(dot3(a, w), (a * w).sum(axis=1))
            _same(sub_scaled(a, s, w), a - s[:, None] * w[None, :])
            _same(outer(s, w), s[:, None] * w[None, :])
            # strided views (columns of a dump's rows)
            big = _rows(rng, n * 4).reshape(n, 12)
            _same(dot3(big[:, 2:5], big[:, 5:8]), (big[:, 2:5] * big[:, 5:8]).sum(axis=1))
            _same(norm2(big[:, 8:11]), (big[:, 8:11] ** 2).sum(axis=1))


def test_dot_of_negative_zeros_is_positive_zero():
    a = np.array([[-0.0, 0.0, -0.0]])
    b = np.array([[1.0, -1.0, 2.0]])        # products -0, -0, -0
    assert np.signbit((a * b).sum(axis=1))[0] == np.signbit(dot3(a, b))[0] == False   # noqa: E712


def test_column_copies():
    rng = np.random.default_rng(3)
    table = rng.standard_normal((4, 5, 28))
    for first in (0, 3, 25):
        _same(columns(table, first), np.ascontiguousarray(table[..., first:first + 3]))
    comp = rng.standard_normal((3, 4, 5))
    _same(interleave(comp), np.ascontiguousarray(comp.transpose(1, 2, 0)))
    assert interleave(comp).flags["C_CONTIGUOUS"] and columns(table, 3).flags["C_CONTIGUOUS"]


def test_gathers():
    rng = np.random.default_rng(7)
    per_id = rng.standard_normal((5, 11, 3))
    frame, ids = rng.integers(0, 5, 40), rng.integers(0, 11, 40)
    _same(gather(per_id, frame, ids), per_id[frame, ids])
    rows = rng.standard_normal((20, 3))
    idx = rng.integers(0, 20, 30)
    _same(take_rows(rows, idx), rows[idx])
    mask = rng.random(20) < 0.5
    _same(take_rows(rows, mask), rows[mask])
    _same(take_rows(rows[:, 0], mask), rows[:, 0][mask])


def test_tangential_force_per_component_keeps_the_broadcast_bits():
    """contact_law.tangential_force on (m, 3) rows (written per component) against its broadcast form."""
    from pygrind.contact_law import tangential_force
    rng = np.random.default_rng(9)
    for n in (0, 1, 6, 2000):
        s, v = rng.standard_normal((n, 3)) * 1e-5, rng.standard_normal((n, 3))
        s[: n // 3] = -0.0
        kt, ct, fn = rng.random(n) * 1e5, rng.random(n), rng.standard_normal(n)
        for k, c in ((kt, ct), (3e4, 2.0)):
            ft, slide, scl = tangential_force(s, v, k, c, 0.5, fn)
            spring = k * np.sqrt((s ** 2).sum(axis=1))
            cap = 0.5 * np.abs(fn)
            want_slide = spring > cap
            want_scale = np.where(want_slide, cap / np.where(want_slide, spring, 1.0), 1.0)
            want = -(k * want_scale)[:, None] * s - np.where(want_slide, 0.0, c)[:, None] * v
            _same(ft, want)
            _same(slide, want_slide)
            _same(scl, want_scale)
