"""The controllers, declared once: every consumer (generator, C driver, simulator, loop,
sweeps, tables, figures) iterates over this table.

Adding a controller is one entry here plus its law in :mod:`birthsim_models.controllers`
(a function ``law(meas, ref, sched, xi, P, p) -> dict`` with the outputs of the shared
interface up to the requested chamber flows ``q_req``; the generator appends the inverse
valve map, read from the run-time map input).  The C id of a controller is its position in :data:`CONTROLLERS`: the
generator emits the C driver's dispatch table in that order.

Pure Python (no CasADi): the runtime reads the names, ids and styles without the
symbolic tools; only the generator resolves ``law``.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Controller:
    """One controller of the table.

    Attributes
    ----------
    name : str
        The name on the command line, in files and in logs.
    law : str
        The function of :mod:`birthsim_models.controllers` that builds its law.
    display : str
        Its name in tables and legends.
    tag : str
        The subscript of its curves (the paper's ``bs`` and ``cimp``).
    color, linestyle : str
        Matplotlib colour and line style of its curves.
    source : str
        Where the design comes from.
    tuning : str
        The generated function that checks a stiffness/damping request for this law
        (inputs q, K_cart, B_cl; outputs K_cl1, K_cl2 and ``margins``, >= 0 when feasible).
    margins : str
        The layout of :mod:`birthsim_models.layout` that names those margins.
    k_pneu : str
        The generated function (inputs q, P) giving the pneumatic stiffness this law tracks
        (eq. 15, or eq. 15 on the effective lengths with dead volumes).
    load_pressures : str
        The generated function (inputs q, F_cart, K_pneud, p) giving the chamber pressures
        that hold a static force at the loaded pose with this law's K_pneu (:mod:`load`).
    full_stiffness : bool
        Whether the law renders a full symmetric K_cart (the schedule's K_clxy); the
        paper's designs render diag(K_clx, K_cly) through eq. (67) and refuse K_clxy != 0.
    """

    name: str
    law: str
    display: str
    tag: str
    color: str
    linestyle: str
    source: str
    tuning: str = "gain_tuning"
    margins: str = "tuning_margins"
    k_pneu: str = "k_pneu"
    load_pressures: str = "load_pressures"
    full_stiffness: bool = False


CONTROLLERS: tuple[Controller, ...] = (
    Controller("backstepping", "backstepping", "backstepping (section 5)", "bs", "tab:blue", "-",
               "paper section 5, Fig. 6"),
    Controller("impedance", "impedance", "linear impedance (section 7)", "cimp", "tab:red", "--",
               "paper section 7, Fig. 7 (not in the text: the design is stated in models/controllers.py)"),
    Controller("backstepping_full", "backstepping_full", "full-model backstepping (Cartesian stiffness)", "bsf",
               "tab:green", "-.", "derived here on the full model (models/backstepping_full.py)",
               tuning="cartesian_tuning", margins="full_tuning_margins", k_pneu="k_pneu_full",
               load_pressures="load_pressures_full", full_stiffness=True),
)

NAMES: tuple[str, ...] = tuple(c.name for c in CONTROLLERS)


class UnknownControllerError(ValueError):
    """A controller name that the table does not have."""


def lookup(name: str) -> Controller:
    """The entry of ``name``; an unknown name is refused with the known ones."""
    for c in CONTROLLERS:
        if c.name == name:
            return c
    raise UnknownControllerError(f"unknown controller {name!r}; known: {', '.join(NAMES)}")



def select(choice: str) -> list[str]:
    """Controller names for a command-line choice: one name, or ``all`` for every entry."""
    if choice == "all":
        return list(NAMES)
    return [lookup(choice).name]
