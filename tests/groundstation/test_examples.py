"""The benchmark missions' start generators and limits: ring starts keep clear of the
no-fly box and can each reach the goal with a margin; stop-and-go moves 1 m per segment."""

import numpy as np
import pytest

from groundstation.examples import MAP0_STARTS, reach_avoid_mission, ring_starts
from groundstation.mission import mission_from_dict
from groundstation.planner import FleetPlanner
from groundstation.trajectory import limit_constants


@pytest.mark.parametrize("seed", [0, 9])
def test_ring_starts_are_the_presets_then_points_clear_of_the_box_and_of_each_other(seed):
    starts = ring_starts(16, seed)
    assert starts.shape == (16, 3)
    assert {tuple(p) for p in starts[:12]} == {tuple(p) for p in MAP0_STARTS}
    beyond = starts[12:]
    assert np.all(np.abs(beyond[:, :2]).max(axis=1) >= 1.35 - 1e-9)  # 0.35 m outside the box [-1,1]²
    assert np.all((beyond >= [-2, -2, 0]) & (beyond <= [2, 2, 2]))
    gaps = np.linalg.norm(starts[:, None] - starts[None], axis=2) + np.eye(16) * 9
    assert gaps.min() >= 0.4 - 1e-9
    assert np.array_equal(reach_avoid_mission(8, seed=seed, starts="ring")["drones"],
                          reach_avoid_mission(8, seed=seed)["drones"])  # up to 12: the presets


def test_every_ring_start_alone_reaches_a_robustness_of_a_tenth():
    doc = reach_avoid_mission(16, seed=9, starts="ring")  # the seed with the hardest ring starts
    for d in doc["drones"][12:]:
        plan = FleetPlanner(mission_from_dict(dict(doc, drones=[d])), mode="R", target_rho=0.1).plan()
        assert plan.rho >= 0.1, (d, plan.rho)


def test_stop_and_go_moves_one_metre_per_segment_at_its_limits():
    doc = reach_avoid_mission(2, seed=0, trajectory="stop-and-go")
    K_v, K_a = limit_constants("stop-and-go")
    step = min(doc["limits"]["v_max"] * doc["period"] / K_v, doc["limits"]["a_max"] * doc["period"] ** 2 / K_a)
    assert step == pytest.approx(1.0)
    with pytest.raises(ValueError, match="starts"):
        reach_avoid_mission(2, starts="grid")
