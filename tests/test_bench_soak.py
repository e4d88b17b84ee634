"""The soak benchmark's own arithmetic and its compile counter (the long run itself is a benchmark)."""

import jax
import numpy as np

from winjax.bench import soak


def test_growth_from_the_chosen_update_to_the_end():
    rows = [{"update": u, "host_rss_bytes": b} for u, b in ((50, 90), (100, 100), (150, 130), (200, 101))]
    g = soak.growth(rows, "host_rss_bytes", 100)
    assert (g["from_update"], g["to_update"], g["start"], g["end"], g["max"]) == (100, 200, 100, 101, 130)
    assert abs(g["percent"] - 1.0) < 1e-12
    assert soak.growth(rows, "host_rss_bytes", 300) is None
    assert soak.growth([{"update": 100, "d": None}, {"update": 200, "d": None}], "d", 0) is None


def test_the_sampler_counts_compilations_and_reads_memory():
    sampler = soak.Sampler()
    f = jax.jit(lambda x: x * 3 + 1)
    f(np.ones(5, np.float32))
    f(np.ones(5, np.float32))  # cached: no new compilation
    f(np.ones(6, np.float32))  # a new shape: one more
    assert sampler.compiles == 2
    info = type("Info", (), {"updates": 7, "steps_per_s": 1.0})()
    sampler(info)
    (s,) = sampler.samples
    assert s["update"] == 7 and s["compiles"] == 2 and s["host_rss_bytes"] > 10 * 2**20


def test_a_soak_writes_its_record_after_every_chunk_and_marks_the_last_complete(tmp_path, monkeypatch):
    import json

    import winjax.ppo.driver as driver

    def fake_train(env, ppo, hp, run, callbacks=(), **kw):
        for u in (10, 20, 30):
            for cb in callbacks:
                cb(type("Info", (), {"updates": u, "steps_per_s": 1.0})())
            with open(out) as f:  # what a run stopped here would leave
                partial = json.load(f)
            assert partial["complete"] is False and partial["updates_done"] == u
        return type("Result", (), {"updates": 30})()

    out = str(tmp_path / "soak.json")
    monkeypatch.setattr(driver, "train", fake_train)
    r = soak.soak("quick", 4, 30, 10, 0, out=out, impl=None)
    assert r["complete"] is True and r["updates_done"] == 30 and len(r["samples"]) == 3
