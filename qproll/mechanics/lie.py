"""Lie-group utilities on SO(3) and SE(3) (docs/mechanics.md §1).

Ordering is Modern Robotics (MR): a twist is V = (ω, v), a wrench is F = (m, f), both spatial (world frame)
unless a name says otherwise, so FᵀV is power [W]. Vectors are 1-D numpy arrays (3 or 6), poses are 4×4
homogeneous transforms.

The seed paper orders twists (v, ω) while keeping wrenches (m, f); :func:`to_paper_order`,
:func:`from_paper_order` and :func:`matrix_to_paper_order` convert at that interface only.

Every trigonometric coefficient below that cancels near θ = 0 is evaluated by its Taylor series for
θ < :data:`SERIES_BELOW` (terms to θ²⁰, so the truncation error is far below machine precision) and by its
closed form above; the compiled assembly uses the same tables and switch point.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "PAPER_PERMUTATION",
    "SERIES",
    "SERIES_BELOW",
    "Ad",
    "ad",
    "closed_form",
    "exp_se3",
    "exp_so3",
    "from_paper_order",
    "inv_pose",
    "left_jacobian_se3",
    "left_jacobian_se3_inv",
    "left_jacobian_so3",
    "left_jacobian_so3_inv",
    "log_se3",
    "log_so3",
    "make_pose",
    "matrix_to_paper_order",
    "series",
    "skew",
    "to_paper_order",
    "vee3",
    "wrench_matrix",
]

_I3 = np.eye(3)

SERIES_BELOW = 1.0
"""The angle θ [rad] below which every coefficient of :data:`SERIES` is evaluated by its Taylor series (and
by its closed form above): the one switch point of the numpy functions here and of the compiled assembly."""

_N_TERMS = 11  # terms to θ²⁰: below SERIES_BELOW the first term left out is under 1e-16 of the sum

# f_n(θ) = Σ_k (−1)^k θ^{2k}/(2k+n)!: f_1 = sinθ/θ, f_2 = (1−cosθ)/θ², f_3 = (θ−sinθ)/θ³,
# f_4 = (θ²/2+cosθ−1)/θ⁴, f_5 = (sinθ−θ+θ³/6)/θ⁵; and e(θ) = 1/θ² − cot(θ/2)/(2θ), the [ω]² coefficient of
# J_l⁻¹ on SO(3): e = −Σ_{n≥1} (−1)^n B_{2n} θ^{2n−2}/(2n)! with the Bernoulli numbers B_2 … B_20.
_BERNOULLI = (1 / 6, -1 / 30, 1 / 42, -1 / 30, 5 / 66, -691 / 2730, 7 / 6, -3617 / 510, 43867 / 798)
_BERNOULLI += (-174611 / 330,)
SERIES = {
    **{
        f"f{n}": tuple((-1.0) ** k / math.factorial(2 * k + n) for k in reversed(range(_N_TERMS)))
        for n in (1, 2, 3, 4, 5)
    },
    "e": tuple(
        reversed([-((-1.0) ** n) * b / math.factorial(2 * n) for n, b in enumerate(_BERNOULLI, start=1)])
    ),
}
"""Series coefficients c_k in θ² of each coefficient (keys "f1" … "f5", "e"), from the highest power down."""


def series(name: str, t2):
    """Σ_k c_k (θ²)^k for the coefficient ``name`` of :data:`SERIES` by Horner's rule, at t2 = θ².

    Plain arithmetic, so it serves floats (Python multiplies them several times faster than numpy
    scalars) and symbolic scalars alike.
    """
    acc = 0.0
    for c in SERIES[name]:
        acc = acc * t2 + c
    return acc


def closed_form(name: str, theta, sin=math.sin, cos=math.cos):
    """The closed form of the coefficient ``name`` of :data:`SERIES` at θ > 0 (it cancels badly near 0:
    use it from :data:`SERIES_BELOW` up). Plain arithmetic on θ and the given sin and cos, so it serves
    floats and symbolic scalars alike."""
    if name == "e":  # singular at θ = 2π
        h = 0.5 * theta
        return 1.0 / theta**2 - cos(h) / (2.0 * theta * sin(h))
    s, c = sin(theta), cos(theta)
    if name == "f1":
        return s / theta
    if name == "f2":
        return (1.0 - c) / theta**2
    if name == "f3":
        return (theta - s) / theta**3
    if name == "f4":
        return (0.5 * theta**2 + c - 1.0) / theta**4
    return (s - theta + theta**3 / 6.0) / theta**5


def _coef(name: str, theta: float) -> float:
    """The coefficient ``name`` of :data:`SERIES` at θ [rad]: relative error below 4e-16 for the series and
    the closed forms of f₁–f₃, below 1e-14 for the closed forms of f₄, f₅ and e just above the switch point
    (they still cancel there; tests/mechanics/test_lie.py)."""
    return series(name, theta * theta) if theta < SERIES_BELOW else closed_form(name, theta)


def skew(x: np.ndarray) -> np.ndarray:
    """The 3×3 skew matrix [x] with [x]y = x × y.

    Of floats for a float vector; of the entries' own type for an object array (the compiled assembly
    traces it over symbolic scalars).
    """
    # plain floats: building an array from numpy scalars costs more than the conversion
    a, b, c = x.tolist() if isinstance(x, np.ndarray) and x.shape == (3,) else (x[0], x[1], x[2])
    return np.array([[0.0, -c, b], [c, 0.0, -a], [-b, a, 0.0]])


def vee3(S: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew`: the 3-vector of the skew part of ``S`` (½(S − Sᵀ))^∨ (floats or, like
    :func:`skew`, symbolic scalars)."""
    return 0.5 * np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def make_pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The 4×4 transform with rotation ``R`` and translation ``p`` [m]."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def inv_pose(T: np.ndarray) -> np.ndarray:
    """T⁻¹ = [[Rᵀ, −Rᵀp], [0, 1]]."""
    R = T[:3, :3]
    Ti = np.eye(4)
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ T[:3, 3]
    return Ti


def Ad(T: np.ndarray) -> np.ndarray:
    """Adjoint Ad_T = [[R, 0], [[p]R, R]] (6×6): maps twists from {Y} to {X} for T = T_XY.

    Wrenches map the other way, F_Y = Ad_Tᵀ F_X.
    """
    R = T[:3, :3]
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[3:, 3:] = R
    A[3:, :3] = skew(T[:3, 3]) @ R
    return A


def ad(V: np.ndarray) -> np.ndarray:
    """Lie bracket matrix ad_V = [[[ω], 0], [[v], [ω]]] of the twist V = (ω, v)."""
    A = np.zeros((6, 6))
    w = skew(V[:3])
    A[:3, :3] = w
    A[3:, 3:] = w
    A[3:, :3] = skew(V[3:])
    return A


def wrench_matrix(F: np.ndarray) -> np.ndarray:
    """W(F) = [[[m], [f]], [[f], 0]] for F = (m, f), so that W(F) V = ad_Vᵀ F (mechanics.md §1, O1).

    A wrench carried along with a body of twist V changes at Ḟ = −ad_VᵀF = −W(F)V.
    """
    m1, m2, m3, f1, f2, f3 = F.tolist() if isinstance(F, np.ndarray) and F.shape == (6,) else F[:6]
    return np.array(
        [
            [0.0, -m3, m2, 0.0, -f3, f2],
            [m3, 0.0, -m1, f3, 0.0, -f1],
            [-m2, m1, 0.0, -f2, f1, 0.0],
            [0.0, -f3, f2, 0.0, 0.0, 0.0],
            [f3, 0.0, -f1, 0.0, 0.0, 0.0],
            [-f2, f1, 0.0, 0.0, 0.0, 0.0],
        ]
    )


def _floats3(x) -> tuple[float, float, float]:
    a, b, c = x.tolist() if isinstance(x, np.ndarray) and x.shape == (3,) else (x[0], x[1], x[2])
    return float(a), float(b), float(c)


def _quadratic(w: tuple[float, float, float], a: float, b: float) -> list[float]:
    """I + a[ω] + b[ω]² row-major, in plain floats: exp, J_l and J_l⁻¹ on SO(3) all have this form, and
    Python multiplies floats several times faster than numpy dispatches small array operations. Uses
    [ω]² = ωωᵀ − θ²I with the diagonal written as −(sum of the other two squares)."""
    x, y, z = w
    xy, xz, yz = b * x * y, b * x * z, b * y * z
    ax, ay, az = a * x, a * y, a * z
    return [
        1.0 - b * (y * y + z * z), xy - az, xz + ay,
        xy + az, 1.0 - b * (x * x + z * z), yz - ax,
        xz - ay, yz + ax, 1.0 - b * (x * x + y * y),
    ]  # fmt: skip


def _mat3_vec(M: list[float], v: tuple[float, float, float]) -> list[float]:
    x, y, z = v
    return [M[0] * x + M[1] * y + M[2] * z, M[3] * x + M[4] * y + M[5] * z, M[6] * x + M[7] * y + M[8] * z]


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rodrigues: exp([ω]) = I + (sinθ/θ)[ω] + ((1−cosθ)/θ²)[ω]², θ = ‖ω‖ [rad]."""
    w3 = _floats3(w)
    theta = math.sqrt(w3[0] ** 2 + w3[1] ** 2 + w3[2] ** 2)
    return np.array(_quadratic(w3, _coef("f1", theta), _coef("f2", theta))).reshape(3, 3)


def log_so3(R: np.ndarray) -> np.ndarray:
    """The rotation vector ω with exp([ω]) = R and ‖ω‖ ≤ π.

    The angle comes from atan2(sinθ, cosθ) (accurate everywhere). For θ < π/2 the axis comes from the skew
    part of R; above, from the symmetric part R + Rᵀ = 2cosθ I + 2(1−cosθ)aaᵀ, whose largest column is
    well conditioned even at θ = π, with the sign taken from the skew part.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist() if isinstance(R, np.ndarray) else R
    # plain floats on the common branch (see _quadratic)
    s1, s2, s3 = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)  # = sinθ · a
    s = math.sqrt(s1 * s1 + s2 * s2 + s3 * s3)
    c = 0.5 * (r00 + r11 + r22 - 1.0)
    theta = math.atan2(s, c)
    if c > 0.0:
        # θ/sinθ = 1/f_1(θ)
        f1 = _coef("f1", theta)
        return np.array([s1 / f1, s2 / f1, s3 / f1])
    R = np.asarray(R, dtype=float)
    s_vec = np.array([s1, s2, s3])
    B = 0.5 * (R + R.T) - c * _I3  # = (1 − cosθ) a aᵀ
    j = int(np.argmax(np.diag(B)))
    a = B[:, j] / math.sqrt(B[j, j] * (1.0 - c))
    a /= math.sqrt(float(a @ a))
    if a @ s_vec < 0.0:
        a = -a
    return theta * a


def exp_se3(X: np.ndarray) -> np.ndarray:
    """exp of the twist X = (ω, v): R = exp([ω]), p = J_l(ω) v."""
    w1, w2, w3, v1, v2, v3 = X.tolist() if isinstance(X, np.ndarray) else X[:6]
    w = (float(w1), float(w2), float(w3))
    theta = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
    R = _quadratic(w, _coef("f1", theta), _coef("f2", theta))
    p = _mat3_vec(_quadratic(w, _coef("f2", theta), _coef("f3", theta)), (float(v1), float(v2), float(v3)))
    return np.array([[*R[0:3], p[0]], [*R[3:6], p[1]], [*R[6:9], p[2]], [0.0, 0.0, 0.0, 1.0]])


def log_se3(T: np.ndarray) -> np.ndarray:
    """Exponential coordinates X = (ω, v) of T, ‖ω‖ ≤ π: ω = log R, v = J_l(ω)⁻¹ p."""
    w = log_so3(T[:3, :3])
    w3 = _floats3(w)
    theta = math.sqrt(w3[0] ** 2 + w3[1] ** 2 + w3[2] ** 2)
    p = T[:3, 3].tolist()
    v = _mat3_vec(_quadratic(w3, -0.5, _coef("e", theta)), (p[0], p[1], p[2]))
    return np.array([*w3, *v])


def left_jacobian_so3(w: np.ndarray) -> np.ndarray:
    """J_l(ω) = Σ [ω]ᵏ/(k+1)! = I + ((1−cosθ)/θ²)[ω] + ((θ−sinθ)/θ³)[ω]²."""
    w3 = _floats3(w)
    theta = math.sqrt(w3[0] ** 2 + w3[1] ** 2 + w3[2] ** 2)
    return np.array(_quadratic(w3, _coef("f2", theta), _coef("f3", theta))).reshape(3, 3)


def left_jacobian_so3_inv(w: np.ndarray) -> np.ndarray:
    """J_l(ω)⁻¹ = I − ½[ω] + (1/θ² − cot(θ/2)/(2θ))[ω]² (defined for θ < 2π)."""
    w3 = _floats3(w)
    theta = math.sqrt(w3[0] ** 2 + w3[1] ** 2 + w3[2] ** 2)
    return np.array(_quadratic(w3, -0.5, _coef("e", theta))).reshape(3, 3)


def _q_block(w: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Lower-left block Q(ω, v) of J_l(X) on SE(3) in MR ordering, J_l = [[J, 0], [Q, J]].

    Q = Σ_{k≥0} (1/(k+2)!) Σ_{i+j=k} [ω]ⁱ[v][ω]ʲ, which sums to
    Q = ½[v] + f₃(θ)([ω][v] + [v][ω] + [ω][v][ω]) + f₄(θ)([ω]²[v] + [v][ω]² − 3[ω][v][ω])
        + ½(f₄(θ) − 3f₅(θ))([ω][v][ω]² + [ω]²[v][ω]),
    where ½(f₄ − 3f₅) = Σ_k (−1)^k (k+1) θ^{2k}/(2k+5)! = (2θ − 3sinθ + θcosθ)/(2θ⁵).
    """
    W = skew(w)
    return _q_from(W, skew(v), W @ W, math.sqrt(float(w @ w)))


def _q_from(W: np.ndarray, Vs: np.ndarray, WW: np.ndarray, theta: float) -> np.ndarray:
    """:func:`_q_block` from [ω], [v], [ω]² and θ = ‖ω‖ (shared with the caller's J(ω) or J(ω)⁻¹)."""
    WV, VW = W @ Vs, Vs @ W
    WVW = WV @ W
    f3, f4, f5 = _coef("f3", theta), _coef("f4", theta), _coef("f5", theta)
    return (
        0.5 * Vs
        + f3 * (WV + VW + WVW)
        + f4 * (WW @ Vs + VW @ W - 3.0 * WVW)
        + 0.5 * (f4 - 3.0 * f5) * (WVW @ W + WW @ VW)
    )


def left_jacobian_se3(X: np.ndarray) -> np.ndarray:
    """J_l(X) = Σ_{k≥0} ad_Xᵏ/(k+1)! = [[J(ω), 0], [Q(ω, v), J(ω)]] (6×6, MR ordering)."""
    J = left_jacobian_so3(X[:3])
    out = np.zeros((6, 6))
    out[:3, :3] = J
    out[3:, 3:] = J
    out[3:, :3] = _q_block(X[:3], X[3:])
    return out


def left_jacobian_se3_inv(X: np.ndarray) -> np.ndarray:
    """J_l(X)⁻¹ = [[J⁻¹, 0], [−J⁻¹QJ⁻¹, J⁻¹]] (6×6, MR ordering)."""
    w = X[:3]
    theta = math.sqrt(float(w @ w))
    W = skew(w)
    WW = W @ W
    Ji = _I3 - 0.5 * W + _coef("e", theta) * WW
    out = np.zeros((6, 6))
    out[:3, :3] = Ji
    out[3:, 3:] = Ji
    out[3:, :3] = -Ji @ _q_from(W, skew(X[3:]), WW, theta) @ Ji
    return out


PAPER_PERMUTATION = np.block([[np.zeros((3, 3)), _I3], [_I3, np.zeros((3, 3))]])
"""Pv = [[0, I], [I, 0]]: swaps the halves of a twist, MR (ω, v) ↔ the seed paper's (v, ω).

The seed keeps wrenches in (m, f), the MR order, so wrenches need no permutation.
"""
PAPER_PERMUTATION.flags.writeable = False

_KINDS = ("twist", "wrench")


def _check_kind(kind: str) -> bool:
    if kind not in _KINDS:
        raise ValueError(f"kind must be 'twist' or 'wrench', got {kind!r}")
    return kind == "twist"


def to_paper_order(x: np.ndarray, kind: str = "twist") -> np.ndarray:
    """Convert a 6-vector from MR order to the seed paper's: a twist (ω, v) → (v, ω); a wrench unchanged."""
    x = np.asarray(x, dtype=float)
    return np.concatenate([x[3:], x[:3]]) if _check_kind(kind) else x.copy()


def from_paper_order(x: np.ndarray, kind: str = "twist") -> np.ndarray:
    """Inverse of :func:`to_paper_order` (the permutation is an involution)."""
    return to_paper_order(x, kind)


def matrix_to_paper_order(M: np.ndarray, rows: str = "twist", cols: str = "twist") -> np.ndarray:
    """Re-express a 6×6 map y = M x in the seed paper's ordering.

    ``rows`` says what y is and ``cols`` what x is ("twist" or "wrench"): twist sides are permuted by
    Pv, wrench sides are left alone. Example: W(F) maps a twist to a wrench, so
    ``matrix_to_paper_order(W, rows="wrench")`` = W Pv = [[[f], [m]], [0, [f]]], the seed's W′.
    """
    M = np.asarray(M, dtype=float)
    if _check_kind(rows):
        M = PAPER_PERMUTATION @ M
    if _check_kind(cols):
        M = M @ PAPER_PERMUTATION
    return M
