"""Robust certificate: one quadratic Lyapunov function for a set of sampled closed loops (LMI).

For the discrete closed-loop matrices ``A_k`` of the vertices of the pose x payload box
(:mod:`design.stability.period_loop`, the sampled loop) we look for one ``P = P^T > 0`` with
``A_k^T P A_k - P < 0`` for every k, and for the best common *decay rate* it certifies.

Why the naive LMI fails here. The loops have poles within 3e-6 of the unit circle (the
PID's integral zeros ``Ki/Kp``: decay 0.0031 to 0.0091 1/s), next to derivative-filter
poles at 500 1/s, and states of very different scales (rad, rad/s, rad s, filter states).
Posed directly (``A^T P A - P``, original coordinates) the margin sought is ~1e-6 of the
data, at the solver's tolerance: solvers report "optimal_inaccurate" or "infeasible" for
loop sets that do have a common P (the 7.5 and 8 kg loops at the nominal pose, say). So:

1. **Tustin form.** ``T_k = (2/Ts)(A_k - I)(A_k + I)^-1``
   (:func:`linmodel.discrete.bilinear_to_continuous`). Since
   ``A^T P A - P = 2 (I - A_c)^-T (A_c^T P + P A_c)(I - A_c)^-1`` with ``A_c = (Ts/2) T``,
   ``A_k^T P A_k - P < 0`` iff ``T_k^T P + P T_k < 0`` for the same P (a congruence): an
   exactly equivalent problem without the ``1 - 3e-6`` cancellation; ``T_k`` has the
   loop's continuous rates [1/s] as eigenvalues.
2. **Modal coordinates.** ``x = W z`` with ``W`` the real modal basis (unit columns) of the
   centre vertex' ``T`` (fallback: ``W = P0^-1/2`` from ``control.lyap``): the centre loop is
   block diagonal, the integral modes decouple from the fast ones, and the sought P has a
   condition number ~10 instead of ~1e7. (In these coordinates the integral modes' right
   eigenvectors turn out common to all payloads at a pose: the payload enters through
   ``H_M^-1`` only, which those modes barely excite.)
3. **Decay-rate form, bisected.** ``T_k^T P + P T_k + 2 alpha P <= 0``, ``I <= P <= kappa I``,
   minimise ``kappa <= cap``, for a fixed ``alpha`` [1/s] (a generalised-eigenvalue problem,
   quasi-convex in ``alpha``), bisected on ``alpha`` below ``alpha_max = min_k (-max Re
   eig T_k)`` (no common P can certify more than the slowest vertex pole). ``alpha > 0``
   certifies; ``V = x^T P x`` then decays at least at ``2 alpha`` (Tustin sense), and the
   discrete contraction ``rho = max_k ||A_k||_P < 1`` per sample is reported too.
4. **Every answer verified, not trusted.** A P the solver returns (whatever its status) is
   scored by its exact decay rate (largest generalised eigenvalue of
   ``(T_k^T P + P T_k, P)``, Cholesky-whitened): a verified *lower* bound on the best rate.
   Where the primal fails, the dual certificate (``Z_k >= 0``, ``sum tr Z_k = 1``,
   ``Y = sum_k (T_k + alpha I) Z_k + Z_k (T_k + alpha I)^T >= 0``) is checked the same way:
   with ``lambda_min(Y) = -delta`` it proves that no P with ``cond(P) <= cap`` (modal
   coordinates) has a decay rate above ``alpha + delta n cap / 2``: a verified *upper*
   bound. The result is a bracket ``[decay_rate, decay_upper]`` on the best common rate.

A quadratic function common to the vertices does not by itself cover the interior (the
loop is not affine in pose and payload), so the P found is checked *a posteriori* at every
grid point (:func:`check_common_lyapunov`, :func:`a_posteriori`) with the discrete
condition itself.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from linmodel.discrete import bilinear_to_continuous

from .lmi_coordinates import lmi_coordinates

__all__ = ["LMIResult", "robust_lmi", "check_common_lyapunov",
           "a_posteriori", "decay_rate", "dual_bound", "solve_seconds", "MAX_SOLVE_SECONDS"]

#: An interior-point step on ``N`` LMIs of ``n`` states factors ``N`` dense blocks of
#: ``m = n (n + 1) / 2`` rows (one per entry of P): about ``N m^3`` work, at this many seconds
#: per unit over a whole solve (measured on the README's 2-core machine: 16 vertices of 15
#: states, 0.83 s a solve, 23 iterations; 128 vertices of 30 states ran past 5 minutes and 2 GB).
SECONDS_PER_WORK = 3.0e-8
#: The robust LMI is left out (reported as not run, with this estimate) where one solve is
#: estimated above this [s], unless it counts for the verdict (``require_robust``).
MAX_SOLVE_SECONDS = 10.0


def solve_seconds(vertices: int, states: int) -> float:
    """Estimated seconds of one SDP of the robust LMI on ``vertices`` loops of ``states`` states."""
    m = states * (states + 1) / 2
    return SECONDS_PER_WORK * vertices * m ** 3

#: Solvers tried in order (cvxpy names).
SOLVERS = ("CLARABEL", "SCS")


@dataclass(frozen=True, eq=False)
class LMIResult:
    """Outcome of :func:`robust_lmi`.

    status : the solver's status for the P returned (or the last solve), or why not solved.
    solver : which solver answered.
    margin : the verified common decay rate ``alpha`` [1/s] of the best P found (> 0
        certifies; < 0: the best quadratic function found *grows* at most that fast);
        nan when nothing was solved.
    P : the Lyapunov matrix in the original coordinates (None unless certified).
    vertices : number of closed loops in the LMI.
    reason : in words, when no certificate was found.
    decay_upper : verified upper bound [1/s] on the best common decay rate (over P with
        ``cond <= cap`` in modal coordinates when it comes from the dual).
    upper_source : ``"slowest vertex pole"`` or ``"dual certificate"``.
    alpha_max : ``min_k (-max Re eig T_k)`` [1/s], the slowest vertex pole.
    rho : ``max_k ||A_k||_P`` over the vertices (per-sample contraction of ``sqrt(V)``).
    condition : condition number of P in the conditioned coordinates.
    coords_condition : condition number of the coordinate change ``W``.
    coords : ``W`` (x = W z); ``P_scaled`` : P in z coordinates.
    candidate : the best P found in the original coordinates, even if not certifying.
    solves : number of SDPs solved; seconds : wall time [s].
    log : per solve ``(kind, alpha, status, verified number)``: ``primal`` (its P's rate),
        ``dual`` (its upper bound), ``margin`` (the starting solve's P's rate).
    """

    status: str
    solver: str
    margin: float
    P: np.ndarray | None
    vertices: int
    reason: str = ""
    decay_upper: float = float("nan")
    upper_source: str = ""
    alpha_max: float = float("nan")
    rho: float = float("nan")
    condition: float = float("nan")
    coords_condition: float = float("nan")
    coords: np.ndarray | None = field(default=None, repr=False)
    P_scaled: np.ndarray | None = field(default=None, repr=False)
    candidate: np.ndarray | None = field(default=None, repr=False)
    solves: int = 0
    seconds: float = 0.0
    log: tuple = field(default=(), repr=False)

    @property
    def certified(self) -> bool:
        """A P exists whose *verified* decay rate is positive (whatever the solver's status)."""
        return self.P is not None and np.isfinite(self.margin) and self.margin > 0

    def summary(self) -> dict:
        """JSON-ready numbers."""
        return {"certified": self.certified, "status": self.status, "solver": self.solver,
                "decay_rate_1_per_s": self.margin, "decay_upper_1_per_s": self.decay_upper,
                "upper_source": self.upper_source, "alpha_max_1_per_s": self.alpha_max,
                "rho_vertices": self.rho, "P_condition_modal": self.condition,
                "coords_condition": self.coords_condition, "vertices": self.vertices,
                "solves": self.solves, "seconds": round(self.seconds, 3), "reason": self.reason}


def _sym(M):
    return 0.5 * (M + np.swapaxes(M, -1, -2))


def decay_rate(P: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Exact decay rate ``alpha_k`` [1/s] that P certifies for each ``T_k`` (N, n, n):
    ``T_k^T P + P T_k <= -2 alpha_k P``, i.e. ``-lambda_max(L^-1 (T_k^T P + P T_k) L^-T) / 2``
    with ``P = L L^T`` (coordinate-invariant; > 0 for all k = common Lyapunov function)."""
    L = np.linalg.cholesky(_sym(P))
    Li = np.linalg.inv(L)
    M = _sym(np.swapaxes(T, -1, -2) @ P + P @ T)
    return -0.5 * np.linalg.eigvalsh(_sym(Li @ M @ Li.T))[:, -1]


def dual_bound(Z: list[np.ndarray], T: np.ndarray, alpha: float, cap: float
               ) -> tuple[float, float, float]:
    """Verify a dual (infeasibility) certificate of the decay-rate LMI at ``alpha``.

    ``Z_k`` are projected on the PSD cone and normalised to ``sum tr Z_k = 1``; with
    ``Y = sum_k (T_k + alpha I) Z_k + Z_k (T_k + alpha I)^T`` and ``delta`` the sum of the
    magnitudes of its negative eigenvalues (0 for an exact certificate; solver noise
    otherwise): for any ``P > 0`` with ``T_k^T P + P T_k <= -2 a P`` for all k,
    ``tr(P Y) = sum_k tr(Z_k (L_k(P) + 2 alpha P)) <= -2 (a - alpha) lambda_min(P)`` and
    ``tr(P Y) >= -delta lambda_max(P)``, so ``a <= alpha + delta cond(P) / 2``. And if
    ``z = lambda_min(sum_k Z_k) > 0``, ``Y`` at ``alpha + n delta / (2 z)`` is PSD: no P at
    all certifies a rate above that.

    Returns ``(upper bound on a for cond(P) <= cap, delta, z)``.
    """
    n = T.shape[-1]
    Zs = []
    for z in Z:
        w, V = np.linalg.eigh(_sym(z))
        F = V * np.sqrt(np.clip(w, 0.0, None))
        Zs.append(F @ F.T)
    tr = sum(np.trace(z) for z in Zs)
    if not tr > 0:
        return float("inf"), float("inf"), 0.0
    Zs = [z / tr for z in Zs]
    I = np.eye(n)
    Y = sum((t + alpha * I) @ z + z @ (t + alpha * I).T for t, z in zip(T, Zs))
    lam = np.linalg.eigvalsh(_sym(Y))
    delta = float(-lam[lam < 0].sum())          # tr(P Y) >= -delta lambda_max(P)
    zmin = float(np.linalg.eigvalsh(_sym(sum(Zs)))[0])
    return alpha + delta * cap / 2.0, delta, zmin


def _dual_upper(Z, T, alpha, cap) -> tuple[float, str]:
    """The tighter of :func:`dual_bound`'s (P with cond <= cap) and the bound valid for
    every P: with ``lambda_min(sum Z_k) = z > 0``, ``Y`` at ``alpha + delta / (2 z)`` is PSD."""
    ub, delta, zmin = dual_bound(Z, T, alpha, cap)
    if zmin > 0:
        ub_all = alpha + T.shape[-1] * delta / (2.0 * zmin)
        if ub_all <= ub:
            return ub_all, "dual certificate"
    return ub, f"dual certificate (P with condition <= {cap:g})"


#: Tighter than Clarabel's defaults (1e-8) for the dual: its certificate's residual is
#: what bounds the best rate from above.
DUAL_TOL = {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11, "max_iter": 400}
#: One thread for Clarabel's factorisation: these KKT systems are small, and its threads only
#: compete with each other and the report's second process (the same iterates, 10-25 % faster).
CLARABEL_SETTINGS = {"max_threads": 1}


def _solve(prob, cp, tight: bool = False) -> tuple[str, str]:
    status, solver = "not solved", ""
    for name in SOLVERS:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                settings = {**CLARABEL_SETTINGS, **(DUAL_TOL if tight else {})} if name == "CLARABEL" else {}
                prob.solve(solver=name, **settings)
            status, solver = str(prob.status), name
            if status in ("optimal", "optimal_inaccurate", "infeasible", "infeasible_inaccurate"):
                break
        except (cp.error.SolverError, ValueError, ArithmeticError) as exc:
            status, solver = f"solver error: {str(exc)[:80]}", name
    return status, solver


def _primal(Tz: np.ndarray, alpha: float, cap: float):
    """min kappa s.t. I <= P <= kappa I, kappa <= cap, T_k^T P + P T_k + 2 alpha P <= 0."""
    import cvxpy as cp
    N, n, _ = Tz.shape
    P = cp.Variable((n, n), symmetric=True)
    kap = cp.Variable()
    I = np.eye(n)
    cons = [P >> I, P << kap * I, kap <= cap]
    for k in range(N):
        M = Tz[k].T @ P + P @ Tz[k] + 2.0 * alpha * P
        cons.append(0.5 * (M + M.T) << 0)
    prob = cp.Problem(cp.Minimize(kap), cons)
    status, solver = _solve(prob, cp)
    Pv = None if P.value is None else _sym(np.asarray(P.value))
    return status, solver, Pv


def _margin_lmi(Tz: np.ndarray, cap: float):
    """max t s.t. I <= P <= cap I, T_k^T P + P T_k <= -t I (one solve; a starting P)."""
    import cvxpy as cp
    N, n, _ = Tz.shape
    P = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    I = np.eye(n)
    cons = [P >> I, P << cap * I]
    for k in range(N):
        M = Tz[k].T @ P + P @ Tz[k]
        cons.append(0.5 * (M + M.T) << -t * I)
    prob = cp.Problem(cp.Maximize(t), cons)
    status, solver = _solve(prob, cp)
    return status, solver, None if P.value is None else _sym(np.asarray(P.value))


def _dual(Tz: np.ndarray, alpha: float):
    """max s s.t. Z_k >= 0, sum tr Z_k = 1, sum_k sym((T_k + alpha I) Z_k) >= s I."""
    import cvxpy as cp
    N, n, _ = Tz.shape
    Z = [cp.Variable((n, n), PSD=True) for _ in range(N)]
    s = cp.Variable()
    Y = sum(Tz[k] @ Z[k] + Z[k] @ Tz[k].T + 2.0 * alpha * Z[k] for k in range(N))
    prob = cp.Problem(cp.Maximize(s), [0.5 * (Y + Y.T) >> s * np.eye(n),
                                       sum(cp.trace(z) for z in Z) == 1])
    status, solver = _solve(prob, cp, tight=True)
    if Z[0].value is None:
        return status, None
    return status, [np.asarray(z.value) for z in Z]


def _verified_rate(Pz: np.ndarray | None, Tn: np.ndarray, r: float) -> float:
    """The exact common decay rate [1/s] that ``Pz`` certifies for ``Tn`` (rates in units of r);
    -inf when there is no usable P."""
    if Pz is None or not np.all(np.isfinite(Pz)):
        return -np.inf
    try:
        return float(decay_rate(Pz, Tn).min() * r)
    except np.linalg.LinAlgError:
        return -np.inf


@dataclass
class _Bracket:
    """The bisection's state: verified ``lo <= best rate <= hi`` and the best P found.

    ``Tn`` the vertex matrices in z coordinates scaled by ``1/r``; ``best`` is
    ``(alpha verified, P_z, status, solver)``; ``log`` as :attr:`LMIResult.log`.
    """

    Tn: np.ndarray
    r: float
    cap: float
    hi: float
    lo: float = -np.inf
    source: str = "slowest vertex pole"
    best: tuple | None = None
    log: list = field(default_factory=list)

    def offer(self, kind: str, alpha: float, status: str, solver: str, Pz) -> float:
        """Score a P the solver returned; keep it when it raises ``lo``. Returns its rate."""
        a_P = _verified_rate(Pz, self.Tn, self.r)
        self.log.append((kind, alpha, status, a_P))
        if a_P > self.lo:
            self.lo, self.best = a_P, (a_P, Pz, status, solver)
        return a_P

    def probe(self, alpha: float, with_dual: bool = True) -> bool | None:
        """True: a P was found (lo raised to its verified rate); False: a verified dual
        certificate at ``alpha`` lowered hi; None: neither."""
        status, solver, Pz = _primal(self.Tn, alpha / self.r, self.cap)
        a_P = self.offer("primal", alpha, status, solver, Pz)
        if a_P >= alpha - 1e-3 * max(self.hi - alpha, 1e-3 * abs(alpha)):
            return True
        if not with_dual:
            return None
        return False if self.dual_probe(alpha) else None

    def dual_probe(self, alpha: float) -> bool:
        """The dual at ``alpha``: True when its verified certificate lowered ``hi``."""
        dstatus, Z = _dual(self.Tn, alpha / self.r)
        ub, kind = float("inf"), ""
        if Z is not None and all(np.all(np.isfinite(z)) for z in Z):
            ub, kind = _dual_upper(Z, self.Tn, alpha / self.r, self.cap)
            ub *= self.r
        self.log.append(("dual", alpha, dstatus, ub))
        if ub < self.hi:
            self.hi, self.source = ub, kind
            return True
        return False

    def start(self, alpha_max: float, refine: bool = True) -> None:
        """First bracket: half the slowest pole's rate; failing that, one margin-maximising solve
        (max t: T_k^T P + P T_k <= -t I, I <= P <= cap I), whose P gives a verified lower bound;
        failing that, the trivial bound of P = I (z coordinates).

        Not ``refine`` (the verdict): the margin-maximising solve first. Some P with condition
        <= cap certifies a positive rate exactly when its t > 0, and then its own P does (a
        verified rate >= t / (2 cap)): one solve decides a certificate. Where it does not, the
        dual posed at rate 0, the verdict's threshold (a probe at half the slowest pole's rate
        would only fail too)."""
        if not refine:
            self._margin()
            if self.lo <= 0:
                self.dual_probe(0.0)
        elif not self.probe(0.5 * alpha_max):
            self._margin()
        if self.best is None:
            lam = float(np.linalg.eigvalsh(_sym(self.Tn)).max())
            self.lo, self.best = -lam * self.r, (-lam * self.r, np.eye(self.Tn.shape[-1]), "P = I", "")

    def _margin(self) -> None:
        self.offer("margin", float("nan"), *_margin_lmi(self.Tn, self.cap))

    def bisect(self, steps: int, refine: bool = True) -> None:
        """Up to ``steps`` probes at the bracket's midpoint; ``refine=False`` stops as soon as the
        sign of the best rate is verified (``lo > 0``: a certificate; ``hi <= 0``: none exists)."""
        for _ in range(steps):
            if self.hi - self.lo <= 1e-3 * max(abs(self.lo), abs(self.hi), 1e-12):
                break
            if not refine and (self.lo > 0 or self.hi <= 0):
                break
            mid = 0.5 * (self.lo + self.hi)
            if not refine and mid <= 0:
                # a P found at a rate <= 0 cannot decide the sign: only the dual can (hi <= 0)
                if not self.dual_probe(mid):
                    break
            elif self.probe(mid) is None:
                break


def _failure_reason(br: _Bracket, N: int) -> str:
    """In words, why the best P found does not certify (empty when it does)."""
    a_best, hi, source, cap = br.best[0], br.hi, br.source, br.cap
    if a_best > 0:
        return ""
    reason = (f"no common quadratic Lyapunov function found over the {N} vertex loops: the best one "
              f"found has a verified rate of {a_best:.4g} 1/s (< 0: V may grow), and ")
    if source.startswith("dual certificate") and hi <= 0:
        scope = ("no P" if source == "dual certificate"
                 else f"no P with condition number <= {cap:g} (balanced modal coordinates)")
        return reason + (f"a verified dual certificate shows that {scope} certifies a rate above "
                         f"{hi:.4g} 1/s, so none exists")
    return reason + (f"the best rate lies below {hi:.4g} 1/s ({source}); existence is undecided "
                     "by the solver")


def _single_loop(br: _Bracket, alpha_max: float) -> None:
    """One loop: a quadratic Lyapunov function at half its slowest pole's rate exists and is the
    solution of ``(T + a I)^T P + P (T + a I) = -I`` (a = alpha_max / 2, rates in units of r),
    so no SDP is needed; the slowest pole stays the upper bound (no P certifies a faster rate).
    Interior-point solvers took tens of seconds per solve on this degenerate one-loop problem."""
    from scipy.linalg import solve_continuous_lyapunov
    T = br.Tn[0] + 0.5 * alpha_max / br.r * np.eye(br.Tn.shape[-1])
    try:
        P = _sym(solve_continuous_lyapunov(T.T, -np.eye(T.shape[0])))
        lam = float(np.linalg.eigvalsh(P)[0])
        P = P / lam if lam > 0 and np.all(np.isfinite(P)) else None   # I <= P, as the LMI's P
    except (np.linalg.LinAlgError, ValueError):
        P = None
    br.offer("lyapunov", 0.5 * alpha_max, "optimal" if P is not None else "not solved", "scipy", P)
    if br.best is None:                                           # P = I, as br.start's last resort
        lam = float(np.linalg.eigvalsh(_sym(br.Tn)).max())
        br.lo, br.best = -lam * br.r, (-lam * br.r, np.eye(br.Tn.shape[-1]), "P = I", "")


def robust_lmi(A: np.ndarray, Ts: float, centre: int = 0, cap: float = 1e4, *,
               steps: int = 4, coordinates: str = "modal", refine: bool = True) -> LMIResult:
    """A common quadratic Lyapunov function for the discrete closed loops ``A`` (N, n, n),
    with the best common decay rate it certifies (module docstring: Tustin form, modal
    coordinates, decay-rate bisection, verified bounds).

    Parameters
    ----------
    A : closed-loop transition matrices of the vertices.
    Ts : sample time [s].
    centre : index of the loop whose modes define the coordinates.
    cap : bound on P's condition number in those coordinates (``I <= P <= cap I``); the
        dual's non-existence statement holds for P within it.
    steps : bisection steps on the decay rate after the first bracket.
    coordinates : ``"modal"`` (default), ``"lyap"`` (``P0^-1/2`` of the centre) or
        ``"none"`` (original coordinates; for comparison).
    refine : bisect the bracket for the best rate; ``False``: stop once the verdict is verified
        (a certificate found, or a dual certificate that none exists), so ``decay_rate`` is a
        verified lower bound that may be below the best.
    """
    t0 = time.perf_counter()
    A = np.asarray(A, float)
    N, n, _ = A.shape
    rho_eig = np.abs(np.linalg.eigvals(A)).max(axis=1)
    if np.any(rho_eig >= 1):
        k = int(rho_eig.argmax())
        return LMIResult("not attempted", "", float("nan"), None, N,
                         f"loop {k} is unstable (spectral radius {rho_eig[k]:.6g} >= 1): "
                         "no Lyapunov function can exist", seconds=time.perf_counter() - t0)
    T = bilinear_to_continuous(A, Ts)
    W = lmi_coordinates(T, centre, coordinates)
    Wi = np.linalg.inv(W)
    Tz = Wi @ T @ W
    r = max(1.0, float(np.linalg.norm(Tz, 2, axis=(1, 2)).max()))    # rates in units of r 1/s
    alpha_max = float(-np.linalg.eigvals(T).real.max(axis=1).max())
    br = _Bracket(Tz / r, r, cap, alpha_max)
    if N == 1:
        _single_loop(br, alpha_max)
    else:
        br.start(alpha_max, refine)
        br.bisect(steps, refine)

    a_best, Pz, status, solver = br.best
    Px = Wi.T @ Pz @ Wi                                       # V = z^T Pz z = x^T Wi^T Pz Wi x
    Lz = np.linalg.cholesky(Pz)
    Aw = Lz.T @ (Wi @ A @ W) @ np.linalg.inv(Lz.T)
    rho = float(np.linalg.norm(Aw, 2, axis=(1, 2)).max())
    cert = a_best > 0
    return LMIResult(status, solver, float(a_best), Px if cert else None, N, _failure_reason(br, N),
                     decay_upper=float(br.hi), upper_source=br.source, alpha_max=alpha_max, rho=rho,
                     condition=float(np.linalg.cond(Pz)), coords_condition=float(np.linalg.cond(W)),
                     coords=W, P_scaled=Pz, candidate=Px, solves=len(br.log),
                     seconds=time.perf_counter() - t0, log=tuple(br.log))


def _whitened(P: np.ndarray, A: np.ndarray, coords: np.ndarray | None) -> np.ndarray:
    """``L^T A_z L^-T`` with ``P_z = L L^T`` in coordinates ``x = coords z`` (default: P's own)."""
    if coords is not None:
        Az = np.linalg.solve(coords, A @ coords)
        Pz = _sym(coords.T @ P @ coords)
    else:
        Az, Pz = A, _sym(P)
    L = np.linalg.cholesky(Pz)
    return L.T @ Az @ np.linalg.inv(L.T)


def check_common_lyapunov(P: np.ndarray, A: np.ndarray, Ts: float,
                          coords: np.ndarray | None = None) -> np.ndarray:
    """Largest eigenvalue of ``A_k^T P A_k - P`` relative to P (i.e. of
    ``P^-1/2 A_k^T P A_k P^-1/2 - I = ||A_k||_P^2 - 1``), for every loop of the stack ``A``
    (N, n, n), computed in whitened coordinates (``P = L L^T``; after the change
    ``x = coords z`` when given). Negative everywhere = P is a common Lyapunov function of
    all of them; the magnitude is the per-sample decrease of V at the worst state; ``inf``
    everywhere when P is not positive definite. ``Ts`` is unused (kept for the callers' signature)."""
    A = np.asarray(A, float)
    try:
        Aw = _whitened(P, A, coords)
    except np.linalg.LinAlgError:                    # P not positive definite
        return np.full(A.shape[0], np.inf)
    return np.linalg.eigvalsh(_sym(np.swapaxes(Aw, -1, -2) @ Aw))[:, -1] - 1.0


def a_posteriori(P: np.ndarray, A: np.ndarray, Ts: float, coords: np.ndarray | None = None) -> dict:
    """:func:`check_common_lyapunov` on every loop, summarised: the worst value and where,
    the number of failing loops, the contraction ``rho = max ||A_k||_P`` and the decay rate
    ``-ln(rho) / Ts`` [1/s] of ``sqrt(V)`` it guarantees."""
    lam = check_common_lyapunov(P, A, Ts, coords)
    k = int(lam.argmax())
    rho = float(np.sqrt(max(lam[k] + 1.0, 0.0)))
    return {"max_eig": float(lam[k]), "worst": k, "failures": int((lam >= 0).sum()),
            "points": int(lam.size), "rho": rho,
            "decay_rate_1_per_s": float(-np.log(rho) / Ts) if rho > 0 else float("inf")}
