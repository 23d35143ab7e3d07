"""The controller registry: one place names the controllers, and the simulator, flags and figures follow it."""

import numpy as np
import pytest

from bmpc.config import Config
from bmpc.control import BMPC, BaselineFSM, EgoState
from bmpc.control.types import check_pedestrians, checked_obstacles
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


def _step_inputs(cfg):
    n = cfg.horizon_steps
    rect = np.tile([-1.0, 1.0, -3.5, -2.5], (n, 1))
    rect[:, 2:] += np.linspace(0.0, 4.0, n)[:, None]  # walking into the lane
    return [rect, rect + np.array([3.0, 3.0, 0.0, 0.0])], [(0.0, -3.0, 0.0, 1.2, 1), (3.0, -3.0, 0.0, 0.0, 1)]


def test_inputs_checked_once_per_step_plan_as_the_raw_inputs(cfg):
    """The world checks a step's obstacles and pedestrians once (``checked_obstacles``,
    ``check_pedestrians``); every AV's plan from them equals its plan from the raw inputs."""
    rects, peds = _step_inputs(cfg)
    obs, checked_peds = checked_obstacles(cfg.horizon_steps, rects), check_pedestrians(peds)
    assert checked_obstacles(cfg.horizon_steps, obs) is obs and check_pedestrians(checked_peds) is checked_peds
    ego = EgoState(25.0, 12.0, -0.5)
    for ctrl in (BMPC(cfg), BaselineFSM(cfg)):
        raw, fast = ctrl.plan(ego, rects, None, peds), ctrl.plan(ego, obs, None, checked_peds)
        assert (raw.accel, raw.status, raw.state, raw.sides) == (fast.accel, fast.status, fast.state, fast.sides)
        np.testing.assert_array_equal(raw.x, fast.x)
    assert BaselineFSM(cfg).plan(ego, (), None, peds).state in ("yield", "hard-stop")


def test_checks_still_refuse_bad_input_and_inputs_checked_for_another_horizon():
    cfg = Config()
    rects, _ = _step_inputs(cfg)
    with pytest.raises(ValueError, match="pedestrian 1 must be 4 or 5 finite numbers"):
        check_pedestrians([(0.0, 1.0, 0.0, 0.0), (0.0, float("nan"), 0.0, 0.0)])
    other = checked_obstacles(cfg.horizon_steps - 1, [r[1:] for r in rects])
    with pytest.raises(ValueError, match=r"obstacle 0 must have shape \(50, 4\)"):
        BaselineFSM(cfg).plan(EgoState(25.0, 12.0), other)
    inverted = rects[0].copy()
    inverted[3, 0] = 5.0
    with pytest.raises(ValueError, match="inverted rectangle"):
        checked_obstacles(cfg.horizon_steps, [inverted])
