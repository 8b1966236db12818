"""The ``[target]`` table: the terminal position and velocity (thesis eq. (4.1)).

That the target is above ground is checked by the scenario (:mod:`pdgsim.config.scenario`) with
the other boundary conditions.
"""

from __future__ import annotations

from dataclasses import dataclass

from pdgsim.config.table import Table, Vec3


@dataclass(frozen=True)
class Target:
    """Terminal position and velocity; terminal attitude is upright with ω = 0 (eq. 4.1).

    Attributes
    ----------
    position : r(t_f), m (the CoM; the MuJoCo plant's feet touch at ``plant.touchdown_height``)
    velocity : v(t_f), m/s
    hover : end in hover, F(t_f) = (0, 0, m |g|), τ(t_f) = 0 (not in the thesis, which leaves
        u(t_f) free; :attr:`guidance.landing.LandingProblem.terminal_hover`): the plan a
        terminal descent (``[descent]``) continues
    """

    position: Vec3 = (0.0, 0.0, 20.0)
    velocity: Vec3 = (0.0, 0.0, -1.0)
    hover: bool = False


TABLE = Table("target", Target)
