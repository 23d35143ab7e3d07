"""The import structure runs one way: the recording schema and the analysis know nothing of the simulator."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_record_and_analysis_import_nothing_from_sim():
    files = [ROOT / "bmpc" / "record.py", *sorted((ROOT / "analysis").glob("*.py"))]
    assert len(files) >= 6
    for path in files:
        bad = sorted(n for n in _imports(path) if n == "bmpc.sim" or n.startswith("bmpc.sim."))
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_lower_layers_import_no_higher_one():
    """config < frame, vehicle < pedestrian, control, traffic < scenario (specs), record < sim,
    analysis < cli: nothing imports a layer above it."""
    upper = ("bmpc.pedestrian", "bmpc.control", "bmpc.traffic", "bmpc.record", "bmpc.sim", "bmpc.cli", "bmpc.analysis")
    above = {
        "bmpc/config.py": ("bmpc.",),
        "bmpc/controllers.py": (*upper, "bmpc.vehicle", "bmpc.frame"),
        "bmpc/frame.py": (*upper, "bmpc.vehicle"),
        "bmpc/vehicle.py": (*upper, "bmpc.frame"),
        "bmpc/pedestrian": ("bmpc.control", "bmpc.record", "bmpc.sim", "bmpc.cli", "bmpc.analysis", "bmpc.sweep", "bmpc.bench"),
        "bmpc/control": ("bmpc.pedestrian", "bmpc.record", "bmpc.sim", "bmpc.cli", "bmpc.analysis", "bmpc.sweep", "bmpc.bench"),
        "bmpc/scenario": ("bmpc.control", "bmpc.record", "bmpc.sim", "bmpc.cli", "bmpc.analysis", "bmpc.sweep", "bmpc.bench"),
        "bmpc/record.py": ("bmpc.sim", "bmpc.cli", "bmpc.analysis", "bmpc.sweep", "bmpc.bench"),
        "bmpc/sim": ("bmpc.cli", "bmpc.analysis", "bmpc.sweep", "bmpc.bench"),
        "analysis": ("bmpc.sim", "bmpc.cli", "bmpc.sweep", "bmpc.bench"),
        "bmpc/workflows.py": ("bmpc.cli",),
    }
    allowed_in_config = {"bmpc.errors"}
    for where, banned in above.items():
        target = ROOT / where
        for path in [target] if target.is_file() else sorted(target.glob("*.py")):
            for name in _imports(path):
                if name in allowed_in_config:
                    continue
                assert not name.startswith(banned), f"{path.relative_to(ROOT)} imports {name}"
