"""Simulation: the plants the controllers fly (``plants/``: analytic model, MuJoCo truth plant,
actuator model), the eq. (4.5) disturbance schedule, wind, and the ``[plant]`` settings."""
