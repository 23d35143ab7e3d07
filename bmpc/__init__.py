"""bmpc: behaviour-aware MPC of automated vehicles at unsignalized crosswalks.

Blocks, in the order data flows: ``config`` -> ``pedestrian`` (ground-truth behaviour, Table I
features, gap-acceptance classifier, hybrid-automaton predictor) -> ``control`` (B-MPC, baseline
FSM) -> ``sim`` (world, episodes, parallel runs) -> ``record`` (Rerun schema) -> ``analysis``.

The Python API (``bmpc.api``, loaded on first use): ``simulate``, ``load_run``, ``scenarios``, ``Run``,
``run_episode``, ``Config``, ``load_config``, ``load_model``.
"""

__version__ = "0.1.0"

_API = {
    "simulate": ("bmpc.api", "simulate"),
    "load_run": ("bmpc.api", "load_run"),
    "scenarios": ("bmpc.api", "scenarios"),
    "Run": ("bmpc.analysis.frames", "Run"),
    "run_episode": ("bmpc.sim.episode", "run_episode"),
    "Config": ("bmpc.config", "Config"),
    "load_config": ("bmpc.config", "load_config"),
    "load_model": ("bmpc.pedestrian.gap_model", "load_model"),
}
__all__ = ["__version__", *_API]


def __getattr__(name: str):
    """The API's names, imported when first used (``import bmpc`` stays light, and the layers below
    never import the ones above through the package)."""
    if name in _API:
        import importlib

        module, attr = _API[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'bmpc' has no attribute {name!r}")
