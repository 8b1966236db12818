"""Guidance algorithms on the analytic 6-DOF model (SCvx, funnel synthesis, controllers).

Imports numpy, scipy, cvxpy, clarabel and osqp only; never pdgsim or mujoco.
"""
