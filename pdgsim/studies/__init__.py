"""Studies over runs and plans: funnel checks (invariance Monte Carlo, decay), figures."""
