"""The flexible model against beam theory: natural frequencies of a cantilever carrying a tip body,
static tip deflection under gravity, and convergence of M with the number of segments.

Every reference value is computed here (tests/conftest.py holds an independent implementation
of the Euler-Bernoulli frequency equation and of the clamped-free mode shapes), never taken from
numbers the library printed.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import (
    PAPER_URDF,
    cantilever_modal_matrices,
    cantilever_urdf,
    frequencies_hz,
    tip_boundary_determinant,
    tip_frequency_equation,
    tip_roots,
)

import micromacro as mm

# the beam of the frequency tests
L, RHO, EI = 1.0, 2.0, 100.0  # [m], [kg/m], [N m^2]
# Smallest segment count meeting every frequency tolerance below is 18 (worst case: 3 clamped-free
# modes, mass ratio 5, second frequency +0.98 % against 1 %; with 16 it is +1.06 %). 20 is used
# for margin (worst case there +0.92 %). clamped-mass alone meets 0.5 % from 16 segments (+0.43 %).
SEGMENTS = 20
TOL_CLAMPED_MASS = 0.005  # first two frequencies, 2 clamped-mass modes
TOL_ONE_FREE = 0.02  # first frequency, 1 clamped-free mode, no tip rotary inertia
TOL_THREE_FREE = 0.01  # first two frequencies, 3 clamped-free modes, no tip rotary inertia
RADIUS_OF_GYRATION = 0.2 * L  # [m] of the tip body when it has rotary inertia


# ---------------------------------------------------------------- the reference itself
@pytest.mark.parametrize(
    ("mu", "expected"),
    [
        (0.0, [1.87510407, 4.69409113, 7.85475744]),  # 1 + cos cosh = 0
        (1.0, [1.24791741, 4.03113944, 7.13413224]),  # tabulated tip-mass values (mass ratio 1)
    ],
)
def test_reference_frequency_equation_known_roots(mu, expected):
    """The test's own frequency equation reproduces the tabulated roots to 1e-7 (both forms)."""
    np.testing.assert_allclose(tip_roots(3, mu, 0.0), expected, atol=1e-7)
    np.testing.assert_allclose(tip_roots(3, mu, 0.0, closed_form=True), expected, atol=1e-7)


@pytest.mark.parametrize(("mu", "j"), [(0.5, 0.02), (1.0, 0.04), (5.0, 0.2), (0.0, 0.1)])
def test_reference_determinant_is_twice_closed_form(mu, j):
    """The 2x2 tip determinant and the closed-form equation agree (to 1e-10 relative) on a grid."""
    for lam in np.linspace(0.1, 12.0, 60):
        det, closed = tip_boundary_determinant(lam, mu, j), 2.0 * tip_frequency_equation(lam, mu, j)
        assert det == pytest.approx(closed, rel=1e-10, abs=1e-12)


# ---------------------------------------------------------------- 1. natural frequencies
# (mass ratio Mt / (rho L), tip rotary inertia?, tip centre-of-mass offset c / L)
TIP_CASES = [
    (0.0, False, 0.0),
    (0.5, False, 0.0),
    (1.0, False, 0.0),
    (5.0, False, 0.0),
    (0.5, True, 0.0),
    (1.0, True, 0.0),
    (5.0, True, 0.0),
    (1.0, True, 0.1),  # body's centre of mass 0.1 L beyond the tip: exercises S = Mt c
]


def _tip_case(mu: float, rotary: bool, offset: float):
    """(URDF kwargs, exact frequencies [Hz] of the first three modes)."""
    mt = mu * RHO * L
    j_com = mt * RADIUS_OF_GYRATION**2 if rotary else 0.0
    c = offset * L
    j_tip = j_com + mt * c**2  # about the bending axis through the tip
    lam = tip_roots(3, mu, j_tip / (RHO * L**3), mt * c / (RHO * L**2))
    kwargs = dict(length=L, rho=RHO, EI=EI, tip_mass=mt, tip_inertia=j_com, tip_offset=c)
    return kwargs, frequencies_hz(lam, L, RHO, EI)


def _model_frequencies(write_urdf, kwargs, shape: str, modes: int, segments: int = SEGMENTS) -> np.ndarray:
    robot = mm.load_robot(write_urdf(cantilever_urdf(**kwargs)), modes=modes, shape=shape, segments=segments)
    return robot.natural_frequencies(robot.neutral(), locked=True)


@pytest.mark.parametrize(("mu", "rotary", "offset"), TIP_CASES)
def test_clamped_mass_modes_give_exact_frequencies(write_urdf, mu, rotary, offset):
    """Two clamped-mass modes give the first two frequencies within 0.5 % (SEGMENTS segments).

    Observed at 20 segments (model vs exact): the first frequency within 0.02 % in every case,
    the second +0.28 % (no tip body), +0.24 % (mass ratio 0.5), +0.24 % (1), +0.24 % (5); with
    rotary inertia +0.10 %, +0.07 %, +0.02 %; with the body's centre of mass 0.1 L beyond the
    tip +0.09 %. What remains is the segment discretisation (decreases as 1 / segments^2)."""
    kwargs, exact = _tip_case(mu, rotary, offset)
    f = _model_frequencies(write_urdf, kwargs, "clamped-mass", 2)
    rel = f[:2] / exact[:2] - 1.0
    print(f"\nmu={mu} rotary={rotary} offset={offset}: exact {exact[:2]} Hz, model {f[:2]} Hz, rel {rel}")
    assert np.all(np.abs(rel) < TOL_CLAMPED_MASS), rel


@pytest.mark.parametrize(("mu", "rotary", "offset"), [c for c in TIP_CASES if not c[1]])
def test_clamped_free_modes_without_tip_inertia(write_urdf, mu, rotary, offset):
    """Without tip rotary inertia, one clamped-free mode gives the first frequency within 2 %
    (observed -0.02 %, +0.67 %, +0.97 %, +1.36 % for mass ratios 0, 0.5, 1, 5) and three give
    the first two within 1 % (observed: first < 0.07 %; second +0.28 %, +0.73 %, +0.82 %,
    +0.92 % at 20 segments, of which about +0.7 % is modal truncation at mass ratio 5)."""
    kwargs, exact = _tip_case(mu, rotary, offset)
    f1 = _model_frequencies(write_urdf, kwargs, "clamped-free", 1)
    f3 = _model_frequencies(write_urdf, kwargs, "clamped-free", 3)
    rel1 = f1[0] / exact[0] - 1.0
    rel3 = f3[:2] / exact[:2] - 1.0
    print(f"\nmu={mu}: exact {exact[:2]} Hz; 1 mode {f1[0]:.6g} ({rel1:+.3%}); 3 modes {f3[:2]} {rel3}")
    assert abs(rel1) < TOL_ONE_FREE
    assert np.all(np.abs(rel3) < TOL_THREE_FREE), rel3


@pytest.mark.parametrize(("mu", "rotary", "offset"), [c for c in TIP_CASES if c[1]])
def test_clamped_free_modes_converge_slowly_with_tip_inertia(write_urdf, mu, rotary, offset):
    """With tip rotary inertia the clamped-free modes (whose tip moment vanishes) converge slowly.
    Recorded at 20 segments (relative errors of the model against the exact frequencies):

    =============  =========  ==================  ==================
    Mt/rhoL        1 mode f1  3 modes f1 / f2     6 modes f1 / f2
    =============  =========  ==================  ==================
    0.5            +1.08 %    +0.10 % / +11.6 %   +0.02 % / +5.5 %
    1              +1.52 %    +0.15 % / +17.5 %   +0.04 % / +8.3 %
    5              +2.09 %    +0.21 % / +29.6 %   +0.06 % / +13.2 %
    1, c = 0.1 L   +2.65 %    +0.42 % / +15.2 %   +0.16 % / +7.0 %
    =============  =========  ==================  ==================

    (radius of gyration of the tip body 0.2 L about its centre of mass)

    Asserted only what holds for any Ritz basis of the same discrete system: the frequencies drop
    monotonically as modes are added (nested bases) and the first one is reached within 0.5 %
    with three modes; the second frequency stays far off (> 5 %) even with six."""
    kwargs, exact = _tip_case(mu, rotary, offset)
    f = {k: _model_frequencies(write_urdf, kwargs, "clamped-free", k) for k in (1, 3, 6)}
    rel = {k: v[: min(2, k)] / exact[: min(2, k)] - 1.0 for k, v in f.items()}
    print(f"\nmu={mu} offset={offset} exact {exact[:2]}: " + "; ".join(f"{k} modes {rel[k]}" for k in rel))
    assert f[3][0] <= f[1][0] * (1 + 1e-12) and f[6][0] <= f[3][0] * (1 + 1e-12)
    assert f[6][1] <= f[3][1] * (1 + 1e-12)
    assert abs(rel[3][0]) < 0.005
    assert rel[6][1] > 0.05


def _normalised_off_diagonal(a: np.ndarray) -> float:
    d = np.sqrt(np.outer(np.diag(a), np.diag(a)))
    return float(np.abs(a / d - np.eye(len(a))).max())


@pytest.mark.parametrize(("mu", "rotary", "offset"), [*TIP_CASES, (1.0, False, 0.3)])
def test_clamped_mass_modes_are_orthogonal(write_urdf, mu, rotary, offset):
    """The clamped-mass shapes are the exact modes of the beam with its tip body, hence
    orthogonal in the strain energy (EI int phi_k'' phi_l'' dx: K diagonal to 1e-10) and in the
    kinetic energy of beam plus tip body (the model's locked M: off-diagonal terms, normalised by
    the diagonal, vanish as the discretisation error, O(1 / segments^2)). This checks the shapes
    themselves, which the Rayleigh-Ritz frequencies are insensitive to at first order (a mode
    set built without the tip body's first moment S passes the frequency test but has 30 %
    coupling here for c = 0.1 L). Observed coupling: 6e-3 (no tip body) ... 7e-4 at 20
    segments, 16x smaller at 80."""
    kwargs, _ = _tip_case(mu, rotary, offset)
    coupling = []
    for n in (20, 80):
        robot = mm.load_robot(write_urdf(cantilever_urdf(**kwargs)), modes=3, shape="clamped-mass", segments=n)
        s = robot.elastic_index
        assert _normalised_off_diagonal(robot.stiffness_matrix[s, s]) < 1e-10
        coupling.append(_normalised_off_diagonal(robot.mass_matrix(robot.neutral())[s, s]))
    print(f"\nmu={mu} rotary={rotary} offset={offset}: M coupling {coupling[0]:.2e} / {coupling[1]:.2e}")
    assert coupling[0] < 1e-2
    assert coupling[1] < coupling[0] / 10  # ~ 16 for order 2


# ---------------------------------------------------------------- 2. static deflection
@pytest.mark.parametrize("tip_mass", [0.0, 1.0, 5.0])
def test_static_tip_deflection_under_gravity(write_urdf, tip_mass):
    """Horizontal cantilever, gravity -y in the bending plane, three clamped-free modes: the
    static tip deflection is P L^3 / (3 EI) + w L^4 / (8 EI) within 2 % (observed < 0.2 %)."""
    g, ei, rho = 9.81, 1e5, 2.0
    urdf = cantilever_urdf(length=L, rho=rho, EI=ei, tip_mass=tip_mass, modes=3, gravity=(0.0, -g, 0.0))
    robot = mm.load_robot(write_urdf(urdf), segments=SEGMENTS)
    q = robot.static_equilibrium(robot.neutral())
    exact = -(tip_mass * g * L**3 / (3 * ei) + rho * g * L**4 / (8 * ei))
    assert abs(exact) / L < 1e-3  # small load: linear theory applies
    modal = q[robot.elastic_index].sum()  # phi_k(L) = 1
    end = robot.end_effector_position(q, "tip_frame")
    print(f"\nMt={tip_mass}: exact {exact:.6e} m, modal sum {modal:.6e}, tip frame y {end[1]:.6e}")
    assert modal == pytest.approx(exact, rel=0.02)
    assert end[1] == pytest.approx(exact, rel=0.02)
    assert end[0] == pytest.approx(L, abs=1e-6)


# ---------------------------------------------------------------- 7. convergence in segments
SEGMENT_SERIES = [4, 8, 16, 32, 64, 128]
MIN_ORDER = 1.8


def _orders(values: list[np.ndarray]) -> np.ndarray:
    """Observed orders log2(|X_n - X_2n| / |X_2n - X_4n|) of a sequence with n doubling."""
    d = np.array([np.linalg.norm(a - b) for a, b in itertools.pairwise(values)])
    return np.log2(d[:-1] / d[1:])


BLOCKS = {"elastic": np.s_[4:, 4:], "coupling": np.s_[:4, 4:], "rigid": np.s_[:4, :4]}  # 4 rigid joints


# Pinocchio's Data grows as nv^3 (second-order RNEA derivative tensors): a paper robot with 128
# segments per link (nv = 262) allocates about 1 GB and takes 1.5-3.5 s to build, so the
# two-mode clamped-mass series stops at 64 segments to keep the suite fast.
@pytest.mark.parametrize(
    ("modes", "shape", "series"),
    [(1, "clamped-free", SEGMENT_SERIES), (2, "clamped-mass", SEGMENT_SERIES[:-1])],
    ids=["clamped-free-x1-to128", "clamped-mass-x2-to64"],
)
def test_mass_matrix_converges_second_order(modes, shape, series):
    """The elastic, rigid-elastic coupling and rigid blocks of the paper robot's M (at one
    configuration with non-zero deflection) converge with the number of segments at order 2:
    chord interpolation of the deflection and the vanishing rotary inertia of the segments are
    both O(h^2). Orders from successive differences with n >= 8 must be >= 1.8.

    Observed orders (triples 4-8-16, ..., 32-64-128): clamped-free, 1 mode: elastic 2.02, 2.00,
    2.00, 2.00; coupling 2.01, 2.00, 2.00, 2.00; rigid 1.99, 2.00, 2.00, 2.00. clamped-mass,
    2 modes (to 64): elastic 1.96, 1.99, 2.00; coupling 1.97, 1.99, 2.00; rigid 1.90, 1.98, 1.99."""
    q = np.concatenate([[0.3, -0.7, 1.1, 0.4], np.full(2 * modes, 0.01)])
    series = [mm.load_robot(PAPER_URDF, modes=modes, shape=shape, segments=n).mass_matrix(q) for n in series]
    for block, index in BLOCKS.items():
        orders = _orders([m[index] for m in series])
        print(f"\n{shape} x{modes} {block}: observed orders {np.round(orders, 3)}")
        assert np.all(orders[1:] >= MIN_ORDER), (block, orders)


def test_cantilever_modal_mass_converges_to_exact_integral(write_urdf):
    """Bare cantilever (no tip body), three clamped-free modes: the modal mass block converges to
    the exact rho int phi_k phi_l dx (= rho L / 4 on the diagonal, 0 off it) at order 2 and the
    stiffness equals EI int phi_k'' phi_l'' dx (both by quadrature here) to 1e-9.

    Observed relative errors of the mass block (Frobenius): 2.2e-1, 7.3e-2, 1.9e-2, 4.9e-3,
    1.2e-3, 3.1e-4 for 4..128 segments, orders 1.61, 1.91, 1.98, 1.99, 2.00."""
    path = write_urdf(cantilever_urdf(length=L, rho=RHO, EI=EI, modes=3))
    m_exact, k_exact = cantilever_modal_matrices(3, L, RHO, EI)
    np.testing.assert_allclose(np.diag(m_exact), RHO * L / 4, rtol=1e-10)  # known identity
    errors = []
    for n in SEGMENT_SERIES:
        robot = mm.load_robot(path, segments=n)
        s = robot.elastic_index
        m = robot.mass_matrix(robot.neutral())[s, s]
        errors.append(np.linalg.norm(m - m_exact) / np.linalg.norm(m_exact))
        k = robot.stiffness_matrix[s, s]
        np.testing.assert_allclose(k, k_exact, rtol=1e-9, atol=1e-9 * np.abs(k_exact).max())
    errors = np.array(errors)
    orders = np.log2(errors[:-1] / errors[1:])
    print(f"\nmodal mass errors {errors}, orders {np.round(orders, 3)}")
    assert errors[-1] < 5e-4
    assert np.all(np.diff(errors) < 0)
    assert np.all(orders[1:] >= MIN_ORDER), orders
