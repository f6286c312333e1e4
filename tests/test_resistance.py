"""Exact two-sphere resistance functions (tiloop.model.hydro.resistance) against exact solutions and
references.

Independent checks, each with its own tolerance:

- the exact bispherical solutions for motion along the line of centres (X^A: Stimson & Jeffery,
  Proc. R. Soc. A 111, 110, 1926, equal velocities; Maude, Br. J. Appl. Phys. 12, 293, 1961 and
  Brenner, Chem. Eng. Sci. 16, 242, 1961, approach) and for rotation about it (X^C: Jeffery,
  Proc. Lond. Math. Soc. 14, 327, 1915), evaluated here as plain sums;
- the HYDROLIB reference (``two_spheres.json``), whose own two-sphere functions are accurate to
  about 1e-6 .. 1e-4 (measured against the exact solutions above);
- the multipole method at high order (slow tier), which converges to the exact functions;
- the JO near-contact forms and the far-field series.
"""

from __future__ import annotations

import doctest
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from tiloop.model.hydro import resistance

DATA = Path(resistance.TABLE_PATH).parent


def exact_xa(r: float) -> tuple[float, float]:
    """X^A_11, X^A_12 from the bispherical sums (equal spheres, cosh(alpha) = r / d * 1)."""
    alpha = np.arccosh(r)
    n = np.arange(1.0, int(60.0 / alpha) + 50)
    k = 2.0 * n + 1.0
    weight = n * (n + 1.0) / ((2.0 * n - 1.0) * (2.0 * n + 3.0))
    e = np.exp(-k * alpha)  # every hyperbolic function divided by exp(k alpha)
    # Maude / Brenner, spheres approaching: [4 cosh^2 + k^2 sinh^2] / [2 sinh - k sinh(2 alpha)]
    approach = ((1.0 + e) ** 2 + k**2 * np.sinh(alpha) ** 2 * e) / (
        (1.0 - e**2) - k * np.sinh(2.0 * alpha) * e
    )
    lam_apart = 4.0 / 3.0 * np.sinh(alpha) * np.sum(weight * (approach - 1.0))
    # Stimson & Jeffery, equal velocities: 1 - [4 sinh^2 - k^2 sinh^2] / [2 sinh + k sinh(2 alpha)]
    together = ((1.0 - e) ** 2 - k**2 * np.sinh(alpha) ** 2 * e) / (
        (1.0 - e**2) + k * np.sinh(2.0 * alpha) * e
    )
    lam_together = 4.0 / 3.0 * np.sinh(alpha) * np.sum(weight * (1.0 - together))
    return (lam_apart + lam_together) / 2.0, (lam_together - lam_apart) / 2.0


def exact_xc(r: float) -> tuple[float, float]:
    """X^C_11, X^C_12: ``sinh^3(alpha) sum csch^3(m alpha)`` over odd / even m."""
    alpha = np.arccosh(r)
    m = np.arange(1.0, int(40.0 / alpha) + 10)
    terms = np.exp(3.0 * (np.log(np.sinh(alpha)) - np.log(np.sinh(m * alpha))))
    return float(np.sum(terms[0::2])), -float(np.sum(terms[1::2]))


@pytest.fixture(scope="module")
def reference(reference_data: Path) -> dict:
    with open(reference_data / "two_spheres.json") as fh:
        scalar = json.load(fh)["scalar_functions"]
    with np.load(reference_data / "two_spheres.npz") as npz:
        arrays = {key: npz[key] for key in npz.files}
    return {"scalar": scalar, **arrays}


def test_docstring_examples():
    result = doctest.testmod(resistance, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted > 0


@pytest.mark.parametrize("gap", [1e-6, 1e-4, 1e-3, 1e-2, 2e-2, 0.1, 0.5, 1.0, 3.0, 10.0])
def test_xa_matches_exact_bispherical_solution(gap):
    f = resistance.scalars(1.0 + gap)
    x11, x12 = exact_xa(1.0 + gap)
    # Measured: 3e-9 near contact (truncation of the series at t^400 and round-off of the exact
    # sums), 1e-12 at gap 0.02, 1e-15 beyond gap 0.1.
    assert f["XA11"] == pytest.approx(x11, rel=2e-8)
    assert f["XA12"] == pytest.approx(x12, rel=2e-8)


@pytest.mark.parametrize("gap", [1e-6, 1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0])
def test_xc_matches_exact_bispherical_solution(gap):
    f = resistance.scalars(1.0 + gap)
    x11, x12 = exact_xc(1.0 + gap)
    # Measured: 9e-9 (X^C_11) and 5e-8 (X^C_12) near contact, where the fitted tail is the limit.
    assert f["XC11"] == pytest.approx(x11, rel=3e-8)
    assert f["XC12"] == pytest.approx(x12, rel=2e-7)


@pytest.mark.parametrize("name", resistance.NAMES)
def test_matches_hydrolib_reference(reference, name):
    """L2_lub1 at r <= 1.5 (lubricated: exact up to HYDROLIB's accuracy) and L4_lub0 at r >= 4."""
    r = reference["r"]
    f = resistance.scalars(r)[name]
    lub = np.array(reference["scalar"]["L2_lub1"][name])
    near = r <= 1.9
    # HYDROLIB's own exact functions deviate from the exact solutions by up to 3e-5 (X^C_12 at
    # r = 1.01, checked in the tests above); up to 8e-5 for Y^C_12 against our series.
    np.testing.assert_allclose(f[near], lub[near], rtol=1e-4)
    far = r >= 4.0
    mp4 = np.array(reference["scalar"]["L4_lub0"][name])
    np.testing.assert_allclose(f[far], mp4[far], rtol=1e-6)


def test_pair_friction_matches_reference_zeta(reference):
    """Full 12 x 12 friction, lubricated L = 2 rows at r <= 1.5 (eta = 1 there: divide by pi)."""
    for i, r in enumerate(reference["r"]):
        if r > 1.9:
            continue
        pos = reference["positions"][i]
        zeta = reference["zeta"][1, 1, i] / np.pi
        ours = resistance.pair_friction(pos[1] - pos[0])
        np.testing.assert_allclose(ours, zeta, atol=1e-4 * np.abs(zeta).max())


@pytest.mark.parametrize("name", resistance.NAMES)
def test_near_contact_forms(name):
    """F - (h1 / xi + h2 ln(1/xi) + h3 xi ln(1/xi)) tends to a constant A, linearly in xi."""
    h = resistance.table()["h"][resistance.NAMES.index(name)]
    r = 1.0 + np.array([1e-8, 1e-7, 1e-6])
    xi = 2.0 * (r - 1.0)  # the gap as the function sees it (r - 1 is exact in floating point)
    f = resistance.scalars(r)[name]
    constant = f - (h[0] / xi + h[1] * np.log(1.0 / xi) + h[2] * xi * np.log(1.0 / xi))
    # O(xi) terms are below 1e-5 here; the 1/xi term adds round-off of about 1e-16 / xi
    assert np.ptp(constant) < 1e-5


def test_contact_coefficients_of_jeffrey_onishi():
    """The singular coefficients at lambda = 1 (JO 3.17, 4.15, 5.6, 7.10) are the tabulated ones."""
    h = dict(zip(resistance.NAMES, resistance.table()["h"], strict=True))
    assert h["XA11"][:3] == pytest.approx([1 / 4, 9 / 40, 3 / 112])
    assert h["XA12"][:3] == pytest.approx([-1 / 4, -9 / 40, -3 / 112])
    assert h["YA11"][:3] == pytest.approx([0, 1 / 6, 0])
    assert h["YB11"][:3] == pytest.approx([0, -1 / 4, -1 / 8])
    assert h["YC11"][:3] == pytest.approx([0, 1 / 5, 47 / 250])
    assert h["YC12"][:3] == pytest.approx([0, 1 / 20, 31 / 500])
    # X^C at contact: 7 zeta(3) / 8 and -zeta(3) / 8 (Jeffery 1915)
    zeta3 = 1.2020569031595942
    f = resistance.scalars(1.0 + 1e-12)
    assert f["XC11"] == pytest.approx(7 * zeta3 / 8, rel=1e-7)
    assert f["XC12"] == pytest.approx(-zeta3 / 8, rel=1e-6)


def test_far_field_limits():
    """Leading terms in s = 2 r (JO 3.14, 4.13, 5.4, 7.7 at lambda = 1), the next 1/s^2 smaller."""
    r = np.array([3e2, 1e3])
    s = 2.0 * r
    f = resistance.scalars(r)
    np.testing.assert_allclose(f["XA11"] - 1.0, 9.0 / (4.0 * s**2), rtol=1e-5)
    np.testing.assert_allclose(f["XA12"], -3.0 / (2.0 * s), rtol=1e-5)
    np.testing.assert_allclose(f["YA12"], -3.0 / (4.0 * s), rtol=1e-5)
    np.testing.assert_allclose(f["YB12"], 3.0 / (2.0 * s**2), rtol=1e-5)
    np.testing.assert_allclose(f["XC12"], -1.0 / s**3, rtol=1e-5)
    np.testing.assert_allclose(f["YC12"], 1.0 / (2.0 * s**3), rtol=1e-5)
    for name in ("YA11", "XC11", "YC11"):
        np.testing.assert_allclose(f[name], 1.0, atol=1e-5)


def test_smooth_from_contact_to_far_field():
    """No switch between regimes: second differences in log(gap) stay tiny and regular."""
    gaps = np.geomspace(1e-8, 1e3, 4001)
    f = resistance.scalars(1.0 + gaps)
    for name, values in f.items():
        h = resistance.table()["h"][resistance.NAMES.index(name)]
        xi = 2.0 * ((1.0 + gaps) - 1.0)
        regular = values - h[0] / xi - h[1] * np.log(1.0 / xi)
        second = np.diff(regular, 2)
        assert np.all(np.isfinite(values)), name
        assert np.max(np.abs(second)) < 1e-4, name


def test_series_table_reproduces_recurrences():
    """The packaged coefficients are the JO recurrences' (rebuilt here at low order, fast)."""
    spec = importlib.util.spec_from_file_location("make_table", DATA / "make_resistance_table.py")
    make = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make)
    order = 24
    small = make.build(order)
    tab = resistance.table()
    for i, name in enumerate(resistance.NAMES):
        basis = make.singular_coefficients(tab["order"], resistance.PARITY[name])
        packaged = tab["d"][i] + tab["h"][i] @ basis  # back to the plain series coefficients
        rebuilt = small[f"{name}_d"] + small[f"{name}_h"] @ make.singular_coefficients(
            order, resistance.PARITY[name]
        )
        np.testing.assert_allclose(packaged[: order + 1], rebuilt, rtol=1e-12, atol=1e-14)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("r", [1.0 + 1e-8, 1.001, 1.1, 2.5, 40.0])
def test_pair_friction_symmetric_positive_definite_and_covariant(r):
    rng = np.random.default_rng(7)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    zeta = resistance.pair_friction(r * direction)
    assert zeta.dtype == np.float64 and zeta.shape == (12, 12)
    np.testing.assert_allclose(zeta, zeta.T, rtol=0, atol=1e-12 * np.abs(zeta).max())
    assert np.linalg.eigvalsh(zeta).min() > 0
    rot = random_rotation(rng)
    big = np.kron(np.eye(4), rot)  # U1, U2, W1, W2 all rotate (proper rotation)
    rotated = resistance.pair_friction(rot @ (r * direction))
    np.testing.assert_allclose(rotated, big @ zeta @ big.T, atol=1e-11 * np.abs(zeta).max())


def test_pair_friction_exchange_symmetry():
    """Swapping the spheres (d -> -d) permutes the blocks: no preferred sphere."""
    vec = np.array([0.3, -0.4, 1.1])
    perm = np.r_[3:6, 0:3, 9:12, 6:9]
    a = resistance.pair_friction(vec)
    b = resistance.pair_friction(-vec)
    np.testing.assert_allclose(b, a[np.ix_(perm, perm)], atol=1e-13)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="r must be"):
        resistance.scalars([1.5, 1.0])
    with pytest.raises(ValueError, match="r_vec"):
        resistance.pair_friction([1.0, 2.0])


@pytest.mark.slow
def test_high_order_multipole_converges_to_the_series():
    """Multipole at its highest order agrees with the series at r = 3 (measured at L = 6: 9e-9
    relative for Y^B_11, the slowest; each order gains a factor of about 30)."""
    from tiloop.model.hydro.multipole import MAX_ORDER, Multipole

    if MAX_ORDER < 6:
        pytest.skip(f"needs multipole order 6, MAX_ORDER is {MAX_ORDER}")
    zeta = Multipole(order=MAX_ORDER).friction(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 3.0]]))
    ours = resistance.pair_friction([0.0, 0.0, 3.0])
    np.testing.assert_allclose(zeta, ours, atol=3e-8 * np.abs(ours).max())
