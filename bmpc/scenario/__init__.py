"""Named, deterministic scenarios (``bmpc scenarios``): the library, its validation and the scripted
pedestrians. Running them is ``bmpc.sim.scenarios``; their table is ``bmpc.analysis.scenarios``."""
