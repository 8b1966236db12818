"""Settings of the funnel synthesis (thesis §3.5 and §4.2): the ``[funnel]`` scenario table.

Defaults are the thesis values: α = 0.05, κ_tol = 0.5, h = 15, ζ_min = 0.6, w_Q = 15 (balanced
objective (3.82)), λ_w = 0.01 (robust condition (3.86)), and the deviation bounds of eq. (4.3),
except N_s = 2000 samples per node (the thesis's 100 under-estimate γ 1.8x, and the decay check
that certifies the default funnel samples as many) and the validity ``"decay"`` (issue 9: the
default funnel is the largest one found that is invariant on the nonlinear model).
"""

from __future__ import annotations

from dataclasses import dataclass

from guidance.funnel.multipliers import MULTIPLIER_KINDS

Vec3 = tuple[float, float, float]

#: Accepted values of :attr:`FunnelSettings.variant`.
VARIANTS = ("original", "balanced", "robust")
#: Accepted values of :attr:`FunnelSettings.inner_solver`.
SOLVERS = ("clarabel", "scs")
#: Accepted values of :attr:`FunnelSettings.multipliers` (:mod:`guidance.funnel.multipliers`).
MULTIPLIERS = MULTIPLIER_KINDS
#: Accepted values of :attr:`FunnelSettings.validity`.
VALIDITY = ("decay", "lipschitz", "cuts")
#: Accepted values of :attr:`FunnelSettings.rate_limits`.
RATE_LIMITS = ("check", "scale", "lmi")


@dataclass(frozen=True)
class FunnelSettings:
    """Parameters of Algorithm 1 and of the feasible sets (4.2)-(4.3).

    Attributes
    ----------
    variant : str
        ``"original"`` objective (3.65)/(3.77); ``"balanced"`` objective (3.82);
        ``"robust"``: the γ-iteration of the original problem, then one solve with the robust
        invariance condition (3.86) for the scenario's disturbance bounds (thesis §4.2.3).
    multipliers : str
        Local multiplier structure of the nonlinear channels (:mod:`guidance.funnel.multipliers`):
        ``"channels"`` (default) one multiplier and one γ per output group of the channel table
        of §4.2.1 (m, v, Θ, ω), each bounded by the inputs of its own channels; ``"single"`` the
        thesis multiplier (3.67), one γ for all channels against all inputs.
    validity : str
        What makes an iterate of Algorithm 1 acceptable. ``"decay"`` (default): the decay
        condition (3.43) itself, checked on the nonlinear model on the funnel boundary
        (:mod:`guidance.funnel.decay`); γ = c γ̂ with γ̂ sampled on the γ = 0 funnel and the
        smallest c found by bisection over ``max_iterations`` solves. ``"lipschitz"``: γ
        re-sampled on the new funnel with its own gain does not exceed the γ used, so the
        multiplier (3.67) covers the funnel (damped γ steps until it does,
        :mod:`guidance.funnel.synthesis`). Both rest on sampling and both funnels meet the
        decay check on the thesis case; the first drops the sector bound's worst case and gives
        the larger funnel (thesis case: r 32-37 m against 20-23 m). ``"cuts"`` (opt-in): no
        multipliers; the γ = 0 SDP with the decay condition linearised at the boundary points
        where the check finds it broken, round by round until it holds
        (:mod:`guidance.funnel.cuts`); the search of ``"decay"`` when the rounds do not get
        there. At N = 5 its entry is larger in every component than ``"decay"``'s (r 18 %
        against 12 % of (4.4)), in about 90 s instead of 30 s; on the thesis case at N = 30
        the rounds stop within +0.04 1/s of (3.43) and the funnel after the search is a little
        smaller than the default's, in 8.5 min (docs/funnel/README.md).
    window_refine : bool
        Validity ``"decay"`` (default true): after the bisection of c, one more solve with c per
        node window: the largest failing c where that funnel met the checks in the window and
        both neighbours, the smallest passing c elsewhere (kept when it passes the checks). On
        the thesis case at N = 30 it raises the entry from 55 / 72 / 97 / 87 % of (4.4) to
        60 / 77 / 98 / 87 % (r, v, Θ, ω) for one more solve; the decay margin falls from -0.015
        to -0.005 1/s. The last bisection step is solved together with the refinement when a
        failing c is known (c_lo where the c_lo funnel met the checks, the step's c elsewhere):
        when it passes, that is the funnel the step followed by the refinement gives when the
        step's c passes, for one solve fewer (the thesis case at N = 30: 3 channel solves, not
        4); when it misses, the step and the refinement follow (one solve more).
    rate_limits : str
        The rate limits (3.17) of the scenario for the law in the funnel
        (:mod:`guidance.funnel.rates`): ``"check"`` (default) checked and reported in the
        certificate line; ``"scale"``: the funnel returned is the largest β (Q, Y), β ≤ 1, inside
        which the law's command keeps them at the sampled points (the same gain and LMI
        certificate; a rate limiter never acts inside it, so the guarantee holds on rate-limited
        actuators). On the thesis case the law exceeds (3.17) near t_f by up to 4.8x (N = 30),
        and "scale" leaves β ≈ 0.006 at N = 5 (entry x 0.075), β = 0.005 at N = 30 (x 0.071).
        ``"lmi"``: the law's command rate in the SDP (:class:`guidance.funnel.lmi.RateBounds`,
        LMIs about the last funnel's gain, up to 4 passes about the mean of the gains), then the
        "scale" step for what the passes leave; thesis case at N = 30: rates 2.9x / 4.8x →
        0.96x / 1.07x in 4 passes, β = 0.64, entry r 23 %, v 33 %, Θ 46 %, ω 52 % of (4.4)
        with (3.17) kept at the sampled points, 168 s.
    alpha : float
        Decay rate α of eq. (3.43).
    kappa_tol : float
        Fill-ratio tolerance κ_tol of Algorithm 1, eq. (3.79).
    width : float
        Width parameter h of the contraction factor (3.80).
    zeta_min : float
        Minimum contraction factor ζ_min of (3.80).
    samples_per_node : int
        N_s of the spatio-temporal sampling (3.72) and of the decay check of every search
        iterate, per node (the final funnel's checks use 4 N_s fresh samples).
    search_tol : float
        Clarabel tolerance (gap and feasibility) of the solves of the search (validity
        ``"decay"``), made with one step of iterative refinement. The funnel returned is
        certified by the independent LMI check; when its point misses the certificate it is
        solved again at 1e-8 with Clarabel's refinement (the final solve's tolerance).
    threads : int
        Threads of the synthesis: the search's SDP solves (validity ``"decay"``) run up to this
        many at once (the bisection's step after a pass starts beside the step under way, the
        uniform fallback beside the window refinement, the γ sampling beside the check of the
        γ = 0 funnel), and the final funnel's rate check beside its decay check. The funnel is
        the same for every value; with 1 everything runs in turn and nothing in advance. On
        the thesis case at N = 30, 2 (the default; this machine has 2 cores) saves the wall
        time of one of the three channel solves.
    gamma_refine_rounds : int
        Rounds of local search on the sampled maxima of (3.70) (0: sampling (3.72) only). On the
        thesis case 8 rounds raise γ by 15-35 % over 2000 samples per node, more than 4x the
        samples do, and 16 rounds add < 1 %.
    max_iterations : int
        i_max of Algorithm 1 (the thesis converged after 3). 0 returns the γ = 0 funnel of step 2
        (the linearisation's; on the thesis case 84-100 % of (4.4) per group, and not invariant
        on the nonlinear model: the decay check reports where), for reproducing the thesis's
        figures.
    w_q0, w_q : float
        Weights of the balanced objective (3.82).
    lambda_w : float
        λ_w of the robust condition (3.86).
    w_vc : float
        Virtual-control weight w_vc of the regularised inner problem (3.73). The closed form
        used (:mod:`guidance.funnel.lipschitz`) is its solution for every w_vc above
        1/(σ_min(E) ||q||); the virtual control it leaves is reported.
    lmi_margin : float
        Strictness margin: every LMI is imposed as ≤ -margin·I in scaled units, so the
        certificate check (≥ -1e-7 after rescaling) passes with the solver's residuals.
    certificate_tol : float
        Required minimum of the rescaled extreme eigenvalue of every LMI (task: 1e-7).
    inner_solver : str
        Solver of the inner γ-iterations: ``"clarabel"`` (accurate, default) or ``"scs"``. The
        final funnel is always solved by Clarabel and passed through the certificate check.
        Measured on the thesis case: SCS does not reach 1e-4 in 20 000 iterations (≈ 50 s at
        N = 10) and its point fails the certificate, so Clarabel is the default.
    dx_* : float
        Deviation bounds δx_ub of eq. (4.3) (mass kg, position m, velocity m/s, Euler deg,
        ω deg/s); ``dxf_*`` the tighter terminal bounds δx_ub,f; ``du_*`` the input deviation
        bounds δu_ub (N, N m).
    position_lower, position_upper : Vec3
        Position box of x_lb, x_ub in eq. (4.3), m.
    """

    variant: str = "original"
    multipliers: str = "channels"
    validity: str = "decay"
    alpha: float = 0.05
    kappa_tol: float = 0.5
    width: float = 15.0
    zeta_min: float = 0.6
    samples_per_node: int = 2000
    search_tol: float = 1.0e-6
    threads: int = 2
    window_refine: bool = True
    rate_limits: str = "check"
    gamma_refine_rounds: int = 8
    max_iterations: int = 3
    w_q0: float = 1.0
    w_q: float = 15.0
    lambda_w: float = 0.01
    w_vc: float = 1.0e6
    lmi_margin: float = 1.0e-7
    certificate_tol: float = 1.0e-7
    inner_solver: str = "clarabel"
    dx_mass: float = 5000.0
    dx_position: float = 100.0
    dx_velocity: float = 10.0
    dx_euler_deg: float = 15.0
    dx_omega_deg: float = 30.0
    dxf_mass: float = 500.0
    dxf_position: float = 1.0
    dxf_velocity: float = 0.5
    dxf_euler_deg: float = 3.0
    dxf_omega_deg: float = 1.0
    du_force: float = 5.0e4
    du_torque: float = 1.0e3
    position_lower: Vec3 = (-300.0, -300.0, 0.0)
    position_upper: Vec3 = (300.0, 300.0, 500.0)


#: Range checks of the ``[funnel]`` scenario keys: key → (lower, upper, strict-lower).
RANGES: dict[str, tuple[float | None, float | None, bool]] = {
    "funnel.alpha": (0.0, None, True),
    "funnel.kappa_tol": (0.0, 1.0, True),
    "funnel.width": (0.0, None, True),
    "funnel.zeta_min": (0.0, 1.0, True),
    "funnel.samples_per_node": (1, 1_000_000, False),
    "funnel.search_tol": (1.0e-10, 1.0e-3, False),
    "funnel.threads": (1, 8, False),
    "funnel.gamma_refine_rounds": (0, 1000, False),
    "funnel.max_iterations": (0, 1000, False),
    "funnel.w_q0": (0.0, None, True),
    "funnel.w_q": (0.0, None, False),
    "funnel.lambda_w": (0.0, None, True),
    "funnel.w_vc": (0.0, None, True),
    "funnel.lmi_margin": (0.0, 1.0, False),
    "funnel.certificate_tol": (0.0, 1.0, False),
    "funnel.dx_mass": (0.0, None, True),
    "funnel.dx_position": (0.0, None, True),
    "funnel.dx_velocity": (0.0, None, True),
    "funnel.dx_euler_deg": (0.0, 180.0, True),
    "funnel.dx_omega_deg": (0.0, None, True),
    "funnel.dxf_mass": (0.0, None, True),
    "funnel.dxf_position": (0.0, None, True),
    "funnel.dxf_velocity": (0.0, None, True),
    "funnel.dxf_euler_deg": (0.0, 180.0, True),
    "funnel.dxf_omega_deg": (0.0, None, True),
    "funnel.du_force": (0.0, None, True),
    "funnel.du_torque": (0.0, None, True),
}
