"""Closed-loop control laws on a plan (thesis §3.5-3.7): ``funnel_feedback`` holds the funnel
feedback law u = ū(t) + K(t)(x - x̄(t)) of eq. (3.66)."""
