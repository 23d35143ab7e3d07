"""bmpc: behaviour-aware MPC of automated vehicles at unsignalized crosswalks.

Blocks, in the order data flows: ``config`` -> ``pedestrian`` (ground-truth behaviour, Table I
features, gap-acceptance classifier, hybrid-automaton predictor) -> ``control`` (B-MPC, baseline
FSM) -> ``sim`` (world, episodes, parallel runs) -> ``record`` (Rerun schema) -> ``analysis``.
"""

__version__ = "0.1.0"
