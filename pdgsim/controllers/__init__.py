"""Controllers: what flies the plant at each control sample (DESIGN.md "CLI").

:func:`make_controller` builds one by name from :data:`CONTROLLERS`: the built-in controllers
(:data:`BUILTIN_CONTROLLERS`) and the plug-ins registered by installed distributions under the
entry-point group :data:`ENTRY_POINT_GROUP` (``pdgsim.controllers``; the entry point's name is the
controller's name, its value ``"module:Class"``; a plug-in never replaces a built-in name). Every
entry is ``"name": "module:Class"`` where ``Class(plan, scenario, **options)`` implements
:class:`pdgsim.controllers.base.Controller`; the class attribute ``needs_funnel``
(:func:`needs_funnel`) says whether the plan must carry a funnel, so the planner synthesises one
only when it is flown. Modules are imported only when asked for.
"""

from __future__ import annotations

import importlib
import importlib.metadata
from typing import Any

from pdgsim.config.scenario import Scenario
from pdgsim.controllers.base import Controller, ControlUpdate, needs_funnel_of
from pdgsim.errors import BadInput
from pdgsim.files.planfile import Plan

#: The entry-point group external controllers register under.
ENTRY_POINT_GROUP = "pdgsim.controllers"

#: The controllers of DESIGN.md: name → "module:Class".
BUILTIN_CONTROLLERS: dict[str, str] = {
    "open-loop": "pdgsim.controllers.open_loop:OpenLoopController",
    "funnel": "pdgsim.controllers.funnel:FunnelController",
    "funnel-mpc": "pdgsim.controllers.funnel_mpc:FunnelMPCController",
    "standard-mpc": "pdgsim.controllers.standard_mpc:StandardMPCController",
    "recompute": "pdgsim.controllers.recompute:RecomputeController",
}


def plugin_controllers() -> dict[str, str]:
    """The controllers of the ``pdgsim.controllers`` entry points: name → "module:Class"
    (built-in names left out)."""
    found = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    return {ep.name: ep.value for ep in sorted(found, key=lambda ep: ep.name)
            if ep.name not in BUILTIN_CONTROLLERS}


#: Every controller usable by name: built-ins, then the installed plug-ins.
CONTROLLERS: dict[str, str] = {**BUILTIN_CONTROLLERS, **plugin_controllers()}
#: Their names (``--help`` and the unknown-controller message).
CONTROLLER_NAMES = tuple(CONTROLLERS)


def check_controller(name: str, option: str = "--controller") -> None:
    """BadInput (naming ``option``) for a name that is neither built in nor a plug-in."""
    if name not in CONTROLLERS:
        raise BadInput(f"{option}: unknown controller {name!r} "
                       f"(expected one of: {', '.join(CONTROLLER_NAMES)})")


def controller_class(name: str, option: str = "--controller") -> type:
    """The class of controller ``name``, its module imported.

    Raises
    ------
    BadInput
        Unknown name, or a module (or class) that does not import.
    """
    check_controller(name, option)
    module_name, _, cls_name = CONTROLLERS[name].partition(":")
    try:
        module = importlib.import_module(module_name)
        return getattr(module, cls_name)
    except (ImportError, AttributeError) as exc:
        raise BadInput(f"{option}: controller {name!r} is not available ({exc})") from None


def needs_funnel(name: str, option: str = "--controller") -> bool:
    """Whether controller ``name`` flies a plan's funnel (its class's ``needs_funnel``; a class
    that does not say is given one)."""
    return needs_funnel_of(controller_class(name, option))


def make_controller(name: str, plan: Plan, scenario: Scenario, **options: Any) -> Controller:
    """Build controller ``name`` for ``plan`` on ``scenario``.

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_NAMES`.
    plan : Plan
        Reference (and funnel, for the funnel controllers).
    scenario : Scenario
    **options
        Passed to the controller's constructor.

    Raises
    ------
    BadInput
        Unknown name, or a controller whose module is missing.

    With ``[descent] enabled = true`` the controller is wrapped in
    :class:`pdgsim.controllers.descent.TerminalDescent` (the terminal descent after t_f).
    """
    controller = controller_class(name)(plan, scenario, **options)
    if scenario.section("descent").enabled:
        from pdgsim.controllers.descent import TerminalDescent
        controller = TerminalDescent(controller, plan, scenario)
    return controller


__all__ = [
    "BUILTIN_CONTROLLERS",
    "CONTROLLERS",
    "CONTROLLER_NAMES",
    "ENTRY_POINT_GROUP",
    "ControlUpdate",
    "Controller",
    "check_controller",
    "controller_class",
    "make_controller",
    "needs_funnel",
    "plugin_controllers",
]
