"""Demonstration files: exact round trips (npz, robomimic, Minari) and clear errors for bad input.

Everything here runs on small synthetic sets (no physics): bad files are made by truncating,
corrupting and editing a good one, many of them by hypothesis.
"""

import dataclasses
import json
import os
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from winjax.demos import convert
from winjax.demos.io import _write_npz, load_demos, save_demos
from winjax.demos.schema import FIELD_BY_NAME, MODEL_SIZES, SCHEMA_VERSION, STORED, DemoError, Demos
from winjax.scene import SceneConfig, build_scene

FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _unit(rng, n):
    q = rng.normal(size=(n, 4)).astype(np.float32)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def tiny_arrays(lengths=(5, 7), seed=0) -> dict:
    """A valid set of episodes with random contents (stored fields only)."""
    rng = np.random.default_rng(seed)
    n, e = sum(lengths), len(lengths)
    nq, nv, neq, nm = (MODEL_SIZES[k] for k in ("nq", "nv", "neq", "nmocap"))
    obs = rng.normal(size=(n, 21)).astype(np.float32)
    obs[:, 10:14], obs[:, 17:21] = _unit(rng, n), _unit(rng, n)
    ends = np.cumsum(lengths) - 1
    term = np.zeros(n, bool)
    term[ends] = True
    rewards = np.full(n, -1 / 3000, np.float32)
    rewards[ends] = 2.0
    return dict(
        offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        obs=obs,
        actions=rng.uniform(-1, 1, (n, 7)).astype(np.float32),
        ctrl=rng.normal(size=(n, 7)).astype(np.float32),
        qvel=rng.normal(size=(n, nv)).astype(np.float32),
        marker_pos=rng.normal(size=(n, 3)).astype(np.float32),
        marker_quat=_unit(rng, n),
        rewards=rewards,
        terminations=term,
        truncations=np.zeros(n, bool),
        key_states=np.array([[0, 2, t] for t in lengths], np.int64),
        init_ctrl=rng.normal(size=(e, 7)).astype(np.float32),
        init_eq_active=np.zeros((e, neq), bool),
        init_mocap_pos=rng.normal(size=(e, nm, 3)).astype(np.float32),
        init_mocap_quat=_unit(rng, e * nm).reshape(e, nm, 4),
        final_qpos=rng.normal(size=(e, nq)).astype(np.float32),
        final_qvel=rng.normal(size=(e, nv)).astype(np.float32),
        seeds=np.arange(e, dtype=np.int64),
        bind_steps=np.full(e, 1, np.int64),
    )


@pytest.fixture(scope="module")
def scene_hash():
    return build_scene().config_hash


def tiny_meta(scene_hash) -> dict:
    return {
        "schema_version": SCHEMA_VERSION,
        "source": "scripted",
        "scene": json.loads(json.dumps(dataclasses.asdict(SceneConfig()))),
        "scene_hash": scene_hash,
        "control_dt": 1 / 60,
        "recorder_version": "test",
        "date": "2026-01-01T00:00:00+00:00",
        "env": {"max_steps": 20000},
    }


@pytest.fixture
def tiny(scene_hash):
    return Demos.create(tiny_arrays(), tiny_meta(scene_hash))


@pytest.fixture
def good_file(tiny, tmp_path):
    return save_demos(str(tmp_path / "good.npz"), tiny)


def _same(a: Demos, b: Demos):
    assert set(a.arrays) == set(b.arrays)
    for k in a.arrays:
        assert a.arrays[k].dtype == b.arrays[k].dtype, k
        np.testing.assert_array_equal(a.arrays[k], b.arrays[k], err_msg=k)
    assert a.metadata == b.metadata


# -- round trips -----------------------------------------------------------------------------------


def test_npz_round_trip_exact_and_derived_fields(tiny, good_file):
    back = load_demos(good_file)
    _same(tiny, back)
    # Derived fields: next_obs is the next row's obs inside an episode; joint deltas follow from it.
    np.testing.assert_array_equal(back.next_obs[:4], back.obs[1:5])
    np.testing.assert_array_equal(back.joint_deltas, back.next_obs[:, :7] - back.obs[:, :7])
    assert back.num_episodes == 2 and back.lengths.tolist() == [5, 7]
    assert back.states(1).shape == (8, 21)


def test_npz_bytes_are_deterministic(tiny, tmp_path):
    a, b = save_demos(str(tmp_path / "a.npz"), tiny), save_demos(str(tmp_path / "b.npz"), tiny)
    assert open(a, "rb").read() == open(b, "rb").read()


def test_npz_robomimic_minari_npz_chain_is_exact(tiny, tmp_path):
    pytest.importorskip("h5py", reason="the demos extra (h5py, minari) is not installed")
    pytest.importorskip("minari", reason="the demos extra (h5py, minari) is not installed")
    h5 = convert.export_robomimic(tiny, str(tmp_path / "demos.hdf5"))
    from_h5 = convert.import_robomimic(h5)
    _same(tiny, from_h5)
    folder = convert.export_minari(from_h5, str(tmp_path / "minari_set"))
    from_minari = convert.import_minari(folder)
    _same(tiny, from_minari)
    back = load_demos(save_demos(str(tmp_path / "back.npz"), from_minari))
    _same(tiny, back)
    # The files are in the other libraries' own layouts too.
    import h5py

    with h5py.File(h5) as f:
        assert f["data"].attrs["total"] == 12 and f["data/demo_1"].attrs["num_samples"] == 7
        np.testing.assert_array_equal(f["data/demo_0/actions"][()], tiny.episode(0)["actions"])
        assert f["data/demo_0/states"].shape == (5, 1 + MODEL_SIZES["nq"] + MODEL_SIZES["nv"])
    import minari

    ds = minari.MinariDataset(os.path.join(folder, "data"))
    assert ds.total_episodes == 2 and ds.total_steps == 12
    ep = next(ds.iterate_episodes([1]))
    np.testing.assert_array_equal(ep.observations, tiny.states(1))


def test_minari_export_refuses_existing_folder(tiny, tmp_path):
    pytest.importorskip("minari", reason="the demos extra (h5py, minari) is not installed")
    (tmp_path / "exists").mkdir()
    with pytest.raises(FileExistsError):
        convert.export_minari(tiny, str(tmp_path / "exists"))


# -- bad files: structure ----------------------------------------------------------------------------


def _write_raw(path, arrays, meta):
    payload = dict(arrays)
    if meta is not None:
        payload["__metadata__"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    _write_npz(str(path), payload)
    return str(path)


def _expect(path, field, **kw):
    with pytest.raises(DemoError) as info:
        load_demos(path, **kw)
    e = info.value
    assert e.source == str(path) and str(path) in str(e)
    assert e.field == field, str(e)
    assert e.expected and e.found
    return e


MUTATIONS = ("nan", "inf", "float64", "int", "drop_row", "extra_column", "missing")


@FAST
@given(
    field=st.sampled_from([n for n in STORED if n != "offsets"]),
    how=st.sampled_from(MUTATIONS),
    index=st.integers(0, 10_000),
)
def test_mutated_arrays_are_refused_with_the_field_named(scene_hash, tmp_path, field, how, index):
    arrays = tiny_arrays()
    a = arrays[field]
    f = FIELD_BY_NAME[field]
    if how in ("nan", "inf"):
        if f.dtype != "f4":
            how = "float64"
        else:
            a = a.copy()
            a.flat[index % a.size] = np.nan if how == "nan" else -np.inf
    if how == "float64":
        a = a.astype(np.float64 if f.dtype != "f4" else np.float64)
    elif how == "int":
        a = a.astype(np.int32) if f.dtype != "i8" else a.astype(np.float32)
    elif how == "drop_row":
        a = a[:-1]
    elif how == "extra_column":
        a = np.concatenate([a, a[..., :1]], axis=-1) if a.ndim > 1 else np.stack([a, a], axis=-1)
    if how == "missing":
        del arrays[field]
    else:
        arrays[field] = a
    path = _write_raw(tmp_path / f"bad_{field}_{how}.npz", arrays, tiny_meta(scene_hash))
    _expect(path, field)


@FAST
@given(keys=st.tuples(st.integers(-3, 9), st.integers(-3, 9), st.integers(-3, 9)))
def test_key_states_out_of_order_are_refused(scene_hash, tmp_path, keys):
    k0, kp, ki = keys
    if k0 == 0 and 0 < kp < ki and ki == 5:
        return  # a valid triple
    arrays = tiny_arrays()
    arrays["key_states"] = arrays["key_states"].copy()
    arrays["key_states"][0] = keys
    _expect(_write_raw(tmp_path / "keys.npz", arrays, tiny_meta(scene_hash)), "key_states")


@pytest.mark.parametrize("lengths", [(0, 7), (1, 7), (5, 1), (5, 0, 3)])
def test_zero_length_and_one_step_episodes_are_refused(scene_hash, tmp_path, lengths):
    arrays = tiny_arrays((5, 7))
    arrays["offsets"] = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    e = _expect(_write_raw(tmp_path / "len.npz", arrays, tiny_meta(scene_hash)), "offsets")
    assert "step" in e.found


@FAST
@given(value=st.one_of(st.floats(1.0001, 1e6), st.floats(-1e6, -1.0001)), index=st.integers(0, 83))
def test_actions_outside_the_bounds_are_refused(scene_hash, tmp_path, value, index):
    arrays = tiny_arrays()
    arrays["actions"] = arrays["actions"].copy()
    arrays["actions"].flat[index] = value
    e = _expect(_write_raw(tmp_path / "act.npz", arrays, tiny_meta(scene_hash)), "actions")
    assert "[-1, 1]" in e.expected


def test_an_end_inside_an_episode_is_refused(scene_hash, tmp_path):
    arrays = tiny_arrays()
    arrays["terminations"] = arrays["terminations"].copy()
    arrays["terminations"][2] = True
    _expect(_write_raw(tmp_path / "end.npz", arrays, tiny_meta(scene_hash)), "terminations")


@FAST
@given(
    key=st.sampled_from(
        ["schema_version", "source", "scene_hash", "scene", "control_dt", "recorder_version", "date", "env"]
    ),
    bad=st.sampled_from(["missing", None, True, "text", 3, [1], {"a": 1}, -1.0]),
)
def test_bad_metadata_is_refused(scene_hash, tmp_path, key, bad):
    meta = tiny_meta(scene_hash)
    if bad == "missing":
        del meta[key]
    else:
        if type(bad) is type(meta[key]) and bad != -1.0:
            return  # same type: not an error for that key
        if key == "control_dt" and bad == 3:
            return  # an int period is a number
        meta[key] = bad
    _expect(_write_raw(tmp_path / "meta.npz", tiny_arrays(), meta), f"metadata.{key}")


def test_other_schema_version_and_missing_metadata(scene_hash, tmp_path):
    meta = dict(tiny_meta(scene_hash), schema_version=SCHEMA_VERSION + 1)
    _expect(_write_raw(tmp_path / "v.npz", tiny_arrays(), meta), "metadata.schema_version")
    _expect(_write_raw(tmp_path / "nometa.npz", tiny_arrays(), None), "metadata")
    arrays = dict(tiny_arrays(), __metadata__=np.frombuffer(b"{not json", np.uint8))
    _write_npz(str(tmp_path / "badjson.npz"), arrays)
    _expect(str(tmp_path / "badjson.npz"), "metadata")


def test_unknown_member_is_refused(scene_hash, tmp_path):
    arrays = dict(tiny_arrays(), surprise=np.zeros(3))
    _expect(_write_raw(tmp_path / "extra.npz", arrays, tiny_meta(scene_hash)), "surprise")


def test_another_scene_version_is_refused(good_file):
    other = build_scene(SceneConfig(window_mass=7.0))
    e = _expect(good_file, "metadata.scene_hash", scene=other)
    assert other.config_hash in e.expected and "make_bundled" in e.expected
    load_demos(good_file, scene=build_scene())  # the current scene is accepted


def test_missing_file_not_a_zip_and_huge_files(good_file, tmp_path):
    _expect(str(tmp_path / "absent.npz"), "file")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a zip archive" * 10)
    _expect(str(junk), "file")
    e = _expect(good_file, "file", max_bytes=1000)
    assert "1000 bytes" in e.expected
    # A small file whose members expand past the limit (a zip bomb) is refused before expanding.
    bomb = tmp_path / "bomb.npz"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("obs.npy", b"\0" * 5_000_000)
    assert os.path.getsize(bomb) < 100_000
    e = _expect(str(bomb), "file", max_bytes=1_000_000)
    assert "expanded" in e.found


# -- bad files: damaged bytes --------------------------------------------------------------------------


@FAST
@given(frac=st.floats(0.0, 0.999))
def test_truncated_files_give_clear_errors(good_file, tmp_path, frac):
    data = open(good_file, "rb").read()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[: int(len(data) * frac)])
    with pytest.raises(DemoError) as info:
        load_demos(str(cut))
    assert str(cut) in str(info.value)


@FAST
@given(pos=st.integers(0, 10**9), flip=st.integers(1, 255))
def test_corrupt_bytes_give_clear_errors_or_the_same_data(good_file, tmp_path, tiny, pos, flip):
    data = bytearray(open(good_file, "rb").read())
    pos %= len(data)
    data[pos] ^= flip
    bad = tmp_path / "corrupt.npz"
    bad.write_bytes(bytes(data))
    try:
        back = load_demos(str(bad))
    except DemoError as e:
        assert str(bad) in str(e)
    else:  # the byte was in a part nobody reads (a date, a comment): the data must be intact
        _same(tiny, back)


# -- atomic writes ----------------------------------------------------------------------------------


def _leftovers(folder):
    return [p for p in os.listdir(folder) if p.endswith(".tmp") or ".tmp" in p]


def test_invalid_set_is_not_written_and_old_file_survives(tiny, good_file, tmp_path):
    before = open(good_file, "rb").read()
    broken = Demos(arrays=dict(tiny.arrays, actions=tiny.actions * 3), metadata=tiny.metadata)
    with pytest.raises(DemoError):
        save_demos(good_file, broken)
    assert open(good_file, "rb").read() == before
    assert not _leftovers(tmp_path)


def test_crash_while_writing_leaves_the_old_file_whole(tiny, good_file, tmp_path, monkeypatch):
    before = open(good_file, "rb").read()
    calls = {"n": 0}
    real = np.lib.format.write_array

    def failing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full")
        return real(*args, **kwargs)

    monkeypatch.setattr(np.lib.format, "write_array", failing)
    with pytest.raises(OSError, match="disk full"):
        save_demos(good_file, tiny)
    assert calls["n"] == 3
    assert open(good_file, "rb").read() == before
    assert not _leftovers(tmp_path)
    monkeypatch.undo()
    _same(tiny, load_demos(good_file))


def test_robomimic_import_errors_name_the_file(tmp_path):
    h5py = pytest.importorskip("h5py", reason="the demos extra (h5py, minari) is not installed")
    pytest.importorskip("minari", reason="the demos extra (h5py, minari) is not installed")

    p = tmp_path / "empty.hdf5"
    with h5py.File(p, "w") as f:
        f.create_group("other")
    with pytest.raises(DemoError, match="'data'"):
        convert.import_robomimic(str(p))
    junk = tmp_path / "junk.hdf5"
    junk.write_bytes(b"nope")
    with pytest.raises(DemoError, match="HDF5"):
        convert.import_robomimic(str(junk))
    with pytest.raises(DemoError, match="Minari"):
        convert.import_minari(str(tmp_path / "no_such_folder"))
