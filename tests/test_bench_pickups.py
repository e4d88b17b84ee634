"""The pickup probe on one demonstration with almost no noise: it must find the demonstration's own pickup."""

from winjax.bench import pickups


def test_a_near_exact_replay_picks_up_with_the_demos_weld_and_does_not_collide():
    (row,) = pickups.probe(sigma=1e-5, back=8, after=5, envs=2, episodes=[0])
    assert row["demo"] == 0 and 0 < row["pickup_step"] < row["demo_steps"]
    assert row["picked"] == 2 and row["same_weld"] == 2
    assert row["collided_before_pickup"] == 0 and row["collided_after_pickup"] == 0
    assert row["demo_collides_after_pickup"] is False
    assert row["joint_distance_at_pickup_median"] < 1e-2
    text = pickups.report([row], 5)
    assert "all: 2 pickups, 2 with the demonstration's weld, 0 collided within 5 steps" in text
