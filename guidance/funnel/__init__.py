"""Quadratic funnel synthesis around an SCvx reference (thesis §3.5, Algorithm 1).

Modules: ``settings`` (FunnelSettings), ``channels`` (difference dynamics with nonlinear channels,
eqs. (3.39)-(3.42)), ``multipliers`` (the local multiplier structure: one per output group of the
channels, or the thesis's single one (3.67)), ``scaling`` (state/input scaling), ``feasible``
(Q_max, R_max, eqs. (3.59), (3.62), and the speed-limit bound), ``lipschitz`` (γ by sampling,
eqs. (3.70)-(3.73)), ``lmi`` (the SDP (3.77) and its variants (3.82), (3.86), assembled for
Clarabel), ``certificate`` (independent LMI check), ``synthesis`` (the γ-iteration, Algorithm 1).
"""
