"""The controllers bmpc runs, named once.

``--controller``, a recording's ``controller`` field, a run folder's subfolders, the manifest's
``controllers``, the tables' columns, the figures' and the viewer's labels all go by this registry.
It imports nothing heavy: a controller's class is imported when one is built.

>>> from bmpc.controllers import CONTROLLERS, choose, label
>>> CONTROLLERS
('bmpc', 'baseline')
>>> choose("both")
('bmpc', 'baseline')
>>> label("bmpc")
'B-MPC'
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

from bmpc.errors import InputError

if TYPE_CHECKING:
    from bmpc.config import Config


@dataclass(frozen=True)
class ControllerInfo:
    """One controller: its ``name`` (recordings, folders, flags), ``label`` (tables, figures),
    ``colour`` and ``marker`` (figures), the class that ``build`` makes (``"module:Class"``,
    built from the configuration), whether one instance serves every AV of an episode
    (``shared``: B-MPC's compiled QP holds no per-AV state) or each AV gets its own (the FSM), and
    whether it plans on the predictor's crossing predictions (``predicts``: its interaction
    window can open at a ``walk_predicted`` event, Section IV-A)."""

    name: str
    label: str
    colour: str
    marker: str
    factory: str
    shared: bool
    predicts: bool


REGISTRY: dict[str, ControllerInfo] = {
    "bmpc": ControllerInfo("bmpc", "B-MPC", "tab:blue", "o", "bmpc.control.bmpc:BMPC", shared=True, predicts=True),
    "baseline": ControllerInfo(
        "baseline", "baseline", "tab:orange", "s", "bmpc.control.baseline:BaselineFSM", shared=False, predicts=False
    ),
}
CONTROLLERS: tuple[str, ...] = tuple(REGISTRY)
BOTH = "both"


def _choices(allow_both: bool) -> str:
    names = [*CONTROLLERS, BOTH] if allow_both else list(CONTROLLERS)
    return ", ".join(names[:-1]) + " or " + names[-1]


def choose(choice: str, flag: str = "--controller", allow_both: bool = True) -> tuple[str, ...]:
    """The controllers a flag's value names (``both`` = every one); an unknown name is an
    :class:`~bmpc.errors.InputError` naming the flag and the choices."""
    if allow_both and choice == BOTH:
        return CONTROLLERS
    if choice not in REGISTRY:
        raise InputError(f"{flag}: unknown controller {choice!r} (choose {_choices(allow_both)})")
    return (choice,)


def check(names: tuple[str, ...] | list[str], where: str = "--controller") -> tuple[str, ...]:
    """``names`` if every one is a known controller (and there is at least one), else an
    :class:`~bmpc.errors.InputError` naming ``where``."""
    bad = [c for c in names if c not in REGISTRY]
    if bad or not names:
        raise InputError(f"{where}: unknown controller {bad[0]!r} (choose {_choices(False)})" if bad else f"{where}: no controller")
    return tuple(names)


def label(name: str) -> str:
    """The controller's name in tables and figures."""
    return REGISTRY[name].label


def controller_class(name: str) -> type:
    """The controller's class, imported now."""
    module, cls = REGISTRY[name].factory.split(":")
    return getattr(importlib.import_module(module), cls)


def build(name: str, cfg: Config) -> object:
    """A new controller ``name`` for configuration ``cfg``."""
    return controller_class(name)(cfg)
