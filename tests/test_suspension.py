"""Suspension reduction (Eq. 1): hand cases, symmetry, and a direct small-rotation energy check."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from linmodel import Wheel, cg_matrices, planar_suspension, series_element


def wheel(pos, kt=(4e5,) * 3, ks=(1e5,) * 3, ct=(0.0,) * 3, cs=(500.0,) * 3) -> Wheel:
    return Wheel(position=tuple(pos), tyre_stiffness=tuple(kt), suspension_stiffness=tuple(ks),
                 tyre_damping=tuple(ct), suspension_damping=tuple(cs))


def test_series_springs_by_hand():
    k, c = series_element([4e5, 1e5, 3.0], [0, 0, 0], [1e5, 1e5, 6.0], [500, 0, 0])
    assert np.allclose(k, [8e4, 5e4, 2.0])
    # Rigid-tyre limit: the suspension's damper alone.
    k, c = series_element([1e15], [0.0], [1e5], [500.0])
    assert np.isclose(k[0], 1e5) and np.isclose(c[0], 500.0)


def test_series_damping_is_the_low_frequency_limit_of_the_impedances():
    kw, cw, ks, cs = 4e5, 80.0, 1e5, 500.0
    w = 1e-3
    Z = lambda k, c: k + 1j * w * c
    Zs = Z(kw, cw) * Z(ks, cs) / (Z(kw, cw) + Z(ks, cs))
    k, c = series_element([kw], [cw], [ks], [cs])
    assert np.isclose(Zs.real, k[0], rtol=1e-9) and np.isclose(Zs.imag / w, c[0], rtol=1e-6)


def test_parallel_elements_at_the_cg_add():
    K, D = cg_matrices([wheel([0, 0, 0]), wheel([0, 0, 0])])
    assert np.allclose(K[:3, :3], 2 * 8e4 * np.eye(3)) and np.allclose(K[3:, :], 0)
    assert np.allclose(D[:3, :3], 2 * 500 * (4e5 / 5e5) ** 2 * np.eye(3))


def test_symmetric_layout_gives_diagonal_matrices():
    wheels = [wheel([x, y, z]) for x in (-0.4, 0.4) for y in (-0.2, 0.2) for z in (-0.3, 0.3)]
    K, D = cg_matrices(wheels)
    for M in (K, D):
        assert np.allclose(M, np.diag(np.diag(M)), atol=1e-9 * np.abs(M).max())
    # theta_z stiffness by hand: sum k_x y^2 + k_y x^2.
    assert np.isclose(K[5, 5], 8 * 8e4 * (0.2**2 + 0.4**2))
    Kp, _ = planar_suspension(wheels)
    assert np.allclose(Kp, np.diag([K[0, 0], K[1, 1], K[5, 5]]))


def test_one_sided_layout_couples_translation_and_rotation():
    Kp, _ = planar_suspension([wheel([0.3, -0.2, 0.0])])
    # A wheel below the CG: pushing x also rotates about z.
    assert abs(Kp[0, 2]) > 0 and np.allclose(Kp, Kp.T)


@settings(max_examples=30, deadline=None)
@given(pos=st.lists(st.tuples(*[st.floats(-1, 1)] * 3), min_size=1, max_size=4),
       w=st.tuples(*[st.floats(-1, 1)] * 3), t=st.tuples(*[st.floats(-1, 1)] * 3))
def test_stiffness_equals_small_rigid_motion_energy(pos, w, t):
    """Energy of the exact rigid motion (rotation matrix) to second order equals 1/2 x^T K x."""
    rng = np.random.default_rng(len(pos))
    wheels = [wheel(p, kt=rng.uniform(1e4, 1e6, 3), ks=rng.uniform(1e4, 1e6, 3)) for p in pos]
    K, _ = cg_matrices(wheels)
    x = np.concatenate([t, w])
    eps = 1e-5
    energy = 0.0
    R = Rotation.from_rotvec(eps * np.asarray(w)).as_matrix()
    for wh in wheels:
        r = np.asarray(wh.position)
        u = eps * np.asarray(t) + R @ r - r            # exact displacement of the element
        k, _ = series_element(wh.tyre_stiffness, wh.tyre_damping, wh.suspension_stiffness, wh.suspension_damping)
        energy += 0.5 * u @ (k * u)
    quad = 0.5 * eps**2 * x @ K @ x
    assert np.isclose(energy, quad, rtol=1e-4, atol=1e-12 * max(1.0, np.abs(K).max()) * eps**2)
