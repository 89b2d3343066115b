import math

import numpy as np
import pytest
from corridornav.sim import BatchResult, simulate_batch
from corridornav.sim.result import SETTLE_BAND, compute_metrics


def test_metrics_of_a_hand_made_trajectory():
    t = np.arange(6) * 0.5
    pose = np.column_stack([np.arange(6) * 0.3, np.zeros(6), np.zeros(6)])  # 0.3 m per row along x
    state = np.array([[0.2, 0.1], [0.1, 0.0], [0.04, 0.0], [0.06, 0.0], [0.01, 0.01], [0.0, 0.0]])
    u, w = np.full(6, 0.3), np.array([0.1, -0.2, 0.0, 0.05, 0.0, 0.0])
    clearance = np.array([0.5, 0.4, 0.45, 0.3, 0.35, 0.5])
    ranges = np.full((6, 2), 1.0)
    ranges[2, 1] = 5.0
    fresh = np.ones((6, 2), bool)
    m = compute_metrics(t, pose, state, u, w, clearance, 0.33, False, None, ranges, fresh, 5.0)
    assert m["distance"] == pytest.approx(1.5) and m["min_clearance"] == 0.3
    assert m["max_abs_omega"] == 0.2 and m["max_wheel_speed"] == pytest.approx(0.3 + 0.2 * 0.33 / 2)
    assert m["rms_lateral_error"] == pytest.approx(math.sqrt(np.mean(state[:, 0] ** 2)))
    # the last exit from the band |x| <= 0.05, |phi| <= 5 deg is row 3 (x = 0.06): settled from t[4]
    assert SETTLE_BAND[0] == 0.05 and m["settle_time"] == 2.0
    assert m["no_echo_fraction"] == pytest.approx(1 / 12) and not m["goal_reached"] and m["time_to_goal"] is None


def test_indexing_a_batch(pioneer, paper):
    b = simulate_batch("paper-corridor-clear", pioneer, paper, seeds=[2, 9], duration=1.0)
    assert len(b) == 2 and b[-1].meta["seed"] == 9 and b[1].meta["seed"] == 9
    with pytest.raises(IndexError, match="BatchResult: robot index 2 out of range for 2 robots"):
        b[2]
    r = b[0]
    assert r.pose.shape == (int(b.length[0]), 3) and r.t.shape == (int(b.length[0]),)
    np.testing.assert_array_equal(b.metric("distance"), [b[0].metrics["distance"], b[1].metrics["distance"]])
    assert np.isnan(b.metric("time_to_goal")).all()  # None becomes NaN


def test_batch_save_load_round_trip(tmp_path, pioneer, paper):
    b = simulate_batch("paper-corridor-clear", pioneer, paper, seeds=[4, 5], duration=1.0)
    b.save(tmp_path / "batch")
    back = BatchResult.load(tmp_path / "batch.npz")
    for k in ("t", "pose", "state", "u", "omega", "ranges", "fresh", "clearance", "length"):
        np.testing.assert_array_equal(getattr(back, k), getattr(b, k), err_msg=k)
    assert back.metrics == b.metrics and back.status == b.status and back.robot_meta[1]["seed"] == 5


def test_metrics_and_events_are_frozen_typed_records(pioneer, paper):
    import dataclasses

    from corridornav.design.stack.interface import TrueStateController
    from corridornav.sim import simulate
    from corridornav.sim.result import Event, RunMetrics

    # the law on the true state without avoidance drives into the box on the path of paper-corridor
    r = simulate("paper-corridor", pioneer, paper, seed=0, controller=TrueStateController)
    assert isinstance(r.metrics, RunMetrics) and all(isinstance(e, Event) for e in r.events)
    hit = next(e for e in r.events if e.kind == "collision")
    assert hit.surface and len(hit.pose) == 3 and r.metrics.collision
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.metrics.collision = False
    # the former dict interface still reads
    assert r.metrics["min_clearance"] == r.metrics.min_clearance and r.metrics.get("nope", 7) == 7
    assert hit["kind"] == "collision"
    with pytest.raises(KeyError):
        r.metrics["nope"]
    # the JSON form keeps the former keys (runs/*.json unchanged)
    d = r.to_dict()
    assert set(d["metrics"]) == set(RunMetrics.__dataclass_fields__)
    assert {"t", "kind", "detail", "surface", "pose"} == set(next(e for e in d["events"] if e["kind"] == "collision"))
    with pytest.raises(ValueError, match=r"Event.kind: expected one of collision, diverged, goal, sonar-invalid, got 'boom'"):
        Event(t=0.0, kind="boom", detail="")
    with pytest.raises(KeyError, match=r"BatchResult\.metric: expected one of collision"):
        simulate_batch("paper-corridor-clear", pioneer, paper, n=1, duration=0.5).metric("speed")


@pytest.mark.parametrize("L", [1, 2, 7, 300])
def test_batched_metrics_equal_the_single_run_metrics_bit_for_bit(L):
    from corridornav.sim.result import compute_metrics, compute_metrics_batch

    rng = np.random.default_rng(L)
    G, m = 9, 16
    t = 0.1 * np.arange(L)
    pose = np.cumsum(rng.normal(0, 0.03, (G, L, 3)), axis=1)
    state = rng.normal(0, 0.05, (G, L, 2))
    state[:3, L // 2:] = 0.0  # settled runs
    state[3, :] = 0.0  # inside the band throughout
    u, w, clear = rng.uniform(0, 0.3, (G, L)), rng.normal(0, 0.5, (G, L)), rng.uniform(0.05, 1.0, (G, L))
    ranges = rng.uniform(0.2, 5.0, (G, L, m))
    ranges[rng.random((G, L, m)) < 0.2] = 5.0
    fresh = rng.random((G, L, m)) < 0.3
    fresh[4] = False  # no fresh reading at all
    collided = rng.random(G) < 0.5
    goal = [None if g % 2 else 0.1 * g for g in range(G)]
    batch = compute_metrics_batch(t, pose, state, u, w, clear, 0.33, collided, goal, ranges, fresh, 5.0)
    for g in range(G):
        single = compute_metrics(t, pose[g], state[g], u[g], w[g], clear[g], 0.33, bool(collided[g]), goal[g], ranges[g],
                                 fresh[g], 5.0)
        assert batch[g] == single
