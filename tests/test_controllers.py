"""The controller registry: one place names the controllers, and the simulator, flags and figures follow it."""

import pytest

from bmpc.config import Config
from bmpc.control import BMPC, BaselineFSM
from bmpc.controllers import CONTROLLERS, REGISTRY, build, check, choose, label
from bmpc.errors import InputError
from bmpc.sim.world import World
from tests.conftest import assert_user_error, run_cli


def test_choose_names_every_controller_for_both_and_refuses_unknown_names():
    assert choose("both") == CONTROLLERS == ("bmpc", "baseline")
    assert choose("baseline") == ("baseline",)
    with pytest.raises(InputError, match=r"--controller: unknown controller 'mpc' \(choose bmpc, baseline or both\)"):
        choose("mpc")
    with pytest.raises(InputError, match=r"--controller: unknown controller 'both' \(choose bmpc or baseline\)"):
        choose("both", allow_both=False)
    with pytest.raises(InputError, match="manifest: unknown controller 'fsm'"):
        check(["bmpc", "fsm"], "manifest")
    with pytest.raises(InputError, match="no controller"):
        check([])


def test_build_makes_each_registered_class_and_labels_come_from_the_registry():
    cfg = Config()
    assert isinstance(build("bmpc", cfg), BMPC)
    assert isinstance(build("baseline", cfg), BaselineFSM)
    assert [label(c) for c in CONTROLLERS] == ["B-MPC", "baseline"]
    from bmpc.analysis.figures import STYLE

    assert list(STYLE) == list(CONTROLLERS) and STYLE["bmpc"][0] == "B-MPC"


def test_a_shared_controller_serves_every_av_and_the_fsm_is_one_per_av(model):
    cfg = Config()
    for name in CONTROLLERS:
        world = World(cfg, model, name, seed=0, index=0)
        for k in range(400):  # until a second AV is on the road
            world.step(k)
            if len(world.controllers) >= 2:
                break
        plans = list(world.controllers.values())
        assert len(plans) >= 2
        distinct = len({id(c) for c in plans})
        assert distinct == (1 if REGISTRY[name].shared else len(plans)), name


def test_the_cli_refuses_an_unknown_controller_in_one_line(tmp_path):
    proc = run_cli("figure", str(tmp_path), "--controller", "both")
    assert_user_error(proc, "--controller", "'both'", "bmpc or baseline")
