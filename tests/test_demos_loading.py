"""One loading path for demonstrations (`winjax.load_demos`, ``winjax demos check``, ``demos import``).

Every malformed file gets the same one-line error from ``winjax train --demos``, ``winjax demos
check`` and ``winjax demos import`` (file, field, expected, found), with no traceback, no file
changed and no output left behind: a hypothesis test mutates a valid file and checks it. Unusable
demonstrations are refused with the validator's reasons unless allowed; a folder needs no manifest
(a manifest, where present, is checked); a file of DemoSet rows traces in the learner.

Everything is built on conftest.py's short real demonstration (about 550 steps), so the
validator's replays are cheap; no training program is compiled.
"""

import dataclasses
import hashlib
import json
import os
import shutil
import tempfile

import driver_runs as runs
import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import winjax
from winjax import cli
from winjax.demos import convert
from winjax.demos.bundled import MANIFEST, sha256
from winjax.demos.io import MAX_BYTES, METADATA_KEY, _write_npz, save_demos
from winjax.demos.loading import DEMOSET_FIELDS, TASK_FIELDS, check_demos, replay_config, replay_env
from winjax.demos.schema import FIELD_BY_NAME, REQUIRED_METADATA, STORED, DemoError, Demos
from winjax.demos.validate import validate
from winjax.ppo.presets import apply_overrides, preset
from winjax.scene import SceneConfig

# Settings of a tiny run: malformed demonstrations must stop it before anything is compiled.
TINY = [s for s in runs.TINY_TRAIN if not s.startswith(("run.", "ppo.demo_slot"))] + ["ppo.demo_slot=4"]
# No shrinking: each example is a few commands, and a failing one already names its mutation.
FEW = settings(
    max_examples=20,
    deadline=None,
    phases=(Phase.explicit, Phase.reuse, Phase.generate),
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


@pytest.fixture(scope="module")
def tiny_run():
    """The quick preset at TINY settings and its env (the env ``winjax train --set TINY`` makes)."""
    p = apply_overrides(preset("quick"), TINY)
    return p, winjax.make_env(p.env)


@pytest.fixture(scope="module")
def stored(short_demo):
    """The short demonstration's stored arrays and metadata."""
    demos = short_demo[0]
    return {k: demos.arrays[k] for k in STORED}, dict(demos.metadata)


def _sha(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def _write(path, arrays, meta) -> str:
    """An .npz as the writer lays it out, without its checks (so that it can be malformed)."""
    raw = meta if isinstance(meta, bytes) else json.dumps(meta).encode()
    _write_npz(str(path), {**arrays, METADATA_KEY: np.frombuffer(raw, np.uint8)})
    return str(path)


def _error_line(capsys, argv) -> tuple[int, list[str], str]:
    capsys.readouterr()
    rc = cli.main(argv)
    cap = capsys.readouterr()
    return rc, cap.err.strip().splitlines(), cap.out


def _train(path, out, *extra):
    return ["train", "--demos", str(path), "--out", str(out), "--no-progress", *extra, "--set", *TINY]


# -- mutations ------------------------------------------------------------------------------------

ARRAY_KINDS = ("dtype", "extra_column", "nan", "drop_field")
META_KINDS = ("meta_json", "meta_drop", "meta_claim", "meta_env", "meta_hash")
DAMAGE_KINDS = ("truncate", "empty", "text", "pickle")
IMPORTABLE = ARRAY_KINDS + META_KINDS  # mutations a robomimic file can carry too


def _wrong_dtype(a, f):
    return a.astype({"f4": np.float64, "i8": np.float32, "bool": np.int32}[f.dtype])


def mutate(arrays: dict, meta: dict, kind: str, field: str, index: int):
    """(arrays, metadata or raw bytes, the field the error must name, or a prefix of it)."""
    arrays, meta = dict(arrays), json.loads(json.dumps(meta))
    f = FIELD_BY_NAME[field]
    a = arrays[field]
    if kind == "nan" and f.dtype != "f4":
        kind = "dtype"
    if kind == "dtype":
        arrays[field] = _wrong_dtype(a, f)
    elif kind == "extra_column":
        arrays[field] = np.concatenate([a, a[..., :1]], axis=-1) if a.ndim > 1 else np.stack([a, a], axis=-1)
    elif kind == "nan":
        a = a.copy()
        a.flat[index % a.size] = np.nan
        arrays[field] = a
    elif kind == "drop_field":
        del arrays[field]
    elif kind == "meta_json":
        return arrays, b'{"schema_version": 1, "source": ', "metadata"
    elif kind == "meta_drop":
        key = sorted(REQUIRED_METADATA)[index % len(REQUIRED_METADATA)]
        del meta[key]
        return arrays, meta, f"metadata.{key}"
    elif kind == "meta_claim":
        # The scene's hash kept, its settings changed: e.g. 30 Hz control and a matching physics step.
        claims = [
            {"control_dt": 1 / 30, "physics_dt": 1 / 120},
            {"window_mass": 9.0},
            {"servo_kp": [1.0] * 7},
        ]
        meta["scene"].update(claims[index % len(claims)])
        if index % 2:
            meta["control_dt"] = meta["scene"]["control_dt"]
        return arrays, meta, "metadata.scene."
    elif kind == "meta_env":
        meta["env"][TASK_FIELDS[index % len(TASK_FIELDS)]] = ["fast", None, float("nan")][index % 3]
        return arrays, meta, "metadata.env."
    elif kind == "meta_hash":
        meta["scene_hash"] = "0" * 16
        return arrays, meta, "metadata.scene_hash"
    return arrays, meta, field


def damage(path: str, kind: str, frac: float) -> None:
    """Breaks the file at ``path`` in place: cut short, emptied, text, or (.npz) a pickled member."""
    data = open(path, "rb").read()
    if kind == "truncate":
        open(path, "wb").write(data[: max(1, int(len(data) * frac))])
    elif kind == "empty":
        open(path, "wb").close()
    elif kind == "text":
        open(path, "w").write("t,q1,q2\n0,0.1,0.2\n")
    elif kind == "pickle" and path.endswith(".npz"):
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["seeds"] = np.array([{"seed": 0}], dtype=object)
        with open(path, "wb") as f:
            np.savez(f, **arrays)  # np.savez pickles object arrays
    elif kind == "pickle":  # HDF5 holds no pickles: text where numbers belong
        import h5py

        with h5py.File(path, "r+") as f:
            del f["data/demo_0/winjax/seeds"]
            f["data/demo_0/winjax"].create_dataset("seeds", data="zero")


def write_robomimic(path: str, demos: Demos, arrays: dict, meta) -> str:
    """``demos`` exported by winjax, then its winjax fields and metadata replaced by (malformed) ones."""
    h5py = pytest.importorskip("h5py", reason="the demos extra (h5py, minari) is not installed")
    convert.export_robomimic(demos, path)
    with h5py.File(path, "r+") as f:
        f["data"].attrs["winjax_metadata"] = meta.decode() if isinstance(meta, bytes) else json.dumps(meta)
        w = f["data/demo_0/winjax"]
        for name in STORED:
            if name == "offsets":
                continue
            del w[name]
            if name in arrays:  # one episode: a step field is the whole array, an episode field row 0
                w.create_dataset(
                    name, data=arrays[name] if FIELD_BY_NAME[name].rows == "step" else arrays[name][0]
                )
    return path


@FEW
@given(
    kind=st.sampled_from(ARRAY_KINDS + META_KINDS + DAMAGE_KINDS),
    field=st.sampled_from(STORED),
    index=st.integers(0, 10_000),
    frac=st.floats(0.0, 0.999),
)
def test_every_malformed_file_gets_the_same_one_line_error_and_changes_nothing(
    short_demo, stored, tmp_path, capsys, kind, field, index, frac
):
    if kind in IMPORTABLE and field == "offsets":
        field = "actions"  # a robomimic file keeps no offsets (its groups are the episodes)
    folder = tempfile.mkdtemp(dir=tmp_path)
    arrays, meta, named = mutate(*stored, kind, field, index)
    if kind in DAMAGE_KINDS:
        named = "seeds" if kind == "pickle" else "file"
    npz = _write(os.path.join(folder, "bad.npz"), arrays, meta)
    h5 = os.path.join(folder, "bad.hdf5")
    if kind in IMPORTABLE:
        write_robomimic(h5, short_demo[0], arrays, meta)
    else:
        pytest.importorskip("h5py", reason="the demos extra (h5py, minari) is not installed")
        convert.export_robomimic(short_demo[0], h5)
        damage(npz, kind, frac)
        damage(h5, kind, frac)
    before = {p: _sha(p) for p in (npz, h5)}
    listing = sorted(os.listdir(folder))
    out, imported = os.path.join(folder, "run"), os.path.join(folder, "imported.npz")

    rc_train, train_err, _ = _error_line(capsys, _train(npz, out))
    rc_check, check_err, _ = _error_line(capsys, ["demos", "check", npz])
    rc_import, import_err, _ = _error_line(capsys, ["demos", "import", h5, "--out", imported])

    assert (rc_train, rc_check, rc_import) == (2, 2, 2), (train_err, check_err, import_err)
    for err in (train_err, check_err, import_err):
        assert len(err) == 1 and "Traceback" not in err[0], err
    assert train_err == check_err
    prefix = f"winjax: error: {npz}: field '"
    assert train_err[0].startswith(prefix), train_err
    assert train_err[0][len(prefix) :].startswith(named), (named, train_err)
    assert ": expected " in train_err[0] and ", found " in train_err[0]
    if kind in IMPORTABLE:  # the same fault in another format: the same words, its own file named
        assert import_err[0] == train_err[0].replace(npz, h5)
    else:
        assert import_err[0].startswith(f"winjax: error: {h5}: field '"), import_err
    assert {p: _sha(p) for p in (npz, h5)} == before
    assert sorted(os.listdir(folder)) == listing  # no run folder, no imported file, no temporary


def test_a_file_too_large_is_refused_before_it_is_read(tmp_path, capsys, stored):
    path = _write(tmp_path / "huge.npz", *stored)
    with open(path, "r+b") as f:
        f.truncate(MAX_BYTES + 1)  # sparse: nothing is written, and nothing must be read
    stat = os.stat(path)
    for argv in (_train(path, tmp_path / "run"), ["demos", "check", path]):
        rc, err, _ = _error_line(capsys, argv)
        assert rc == 2 and err == [
            f"winjax: error: {path}: field 'file': expected at most {MAX_BYTES} bytes, found {MAX_BYTES + 1} bytes"
        ]
    assert os.stat(path).st_mtime_ns == stat.st_mtime_ns and not os.path.exists(tmp_path / "run")


# -- robomimic imports check before they compute ------------------------------------------------------


def test_robomimic_import_checks_columns_and_metadata_first(short_demo, tmp_path, capsys):
    h5py = pytest.importorskip("h5py", reason="the demos extra (h5py, minari) is not installed")
    demos = short_demo[0]
    foreign = str(tmp_path / "foreign.hdf5")
    convert.export_robomimic(demos, foreign)
    with h5py.File(foreign, "r+") as f:
        del f["data"].attrs["winjax_metadata"]  # a foreign file: read from its 21-number states
        g = f["data/demo_0"]
        obs = g["obs/state"][()]
        del g["obs/state"], g["next_obs/state"]
        g.create_dataset("obs/state", data=obs[:, :20])
    rc, err, _ = _error_line(capsys, ["demos", "import", foreign, "--out", str(tmp_path / "a.npz")])
    assert rc == 2 and err == [
        f"winjax: error: {foreign}: field 'data/demo_0/obs/state': expected shape (T, 21), T >= 2 (the "
        f"paper's state), found shape ({len(obs)}, 20)"
    ]
    corrupt = str(tmp_path / "corrupt.hdf5")
    convert.export_robomimic(demos, corrupt)
    with h5py.File(corrupt, "r+") as f:
        f["data"].attrs["winjax_metadata"] = '{"schema_version": 1,'
    rc, err, _ = _error_line(capsys, ["demos", "import", corrupt, "--out", str(tmp_path / "b.npz")])
    assert rc == 2 and len(err) == 1 and err[0].startswith(f"winjax: error: {corrupt}: field 'metadata': ")
    assert not os.path.exists(tmp_path / "a.npz") and not os.path.exists(tmp_path / "b.npz")


# -- the validator's verdict ----------------------------------------------------------------------


def _unusable(arrays: dict, how: str) -> dict:
    """A copy of a good demonstration that every file check accepts but that no longer replays."""
    a = {k: v.copy() for k, v in arrays.items()}
    if how == "huge_joint_angles":
        a["obs"][100:, 0] = 1e6
    elif how == "zero_window_quaternion":
        a["obs"][:, 10:14] = 0.0
    elif how == "window_and_target_swapped":
        a["obs"] = np.concatenate([a["obs"][:, :7], a["obs"][:, 14:21], a["obs"][:, 7:14]], axis=1)
    elif how == "time_reversed":
        for name in ("obs", "actions", "ctrl", "qvel", "marker_pos", "marker_quat"):
            a[name] = a[name][::-1].copy()
    elif how == "never_picks_up":
        a["actions"][:] = 0.0
    return a


@pytest.mark.parametrize(
    "how",
    [
        "huge_joint_angles",
        "zero_window_quaternion",
        "window_and_target_swapped",
        "time_reversed",
        "never_picks_up",
    ],
)
def test_unusable_demos_are_refused_with_the_validators_reasons_unless_allowed(
    stored, tiny_run, tmp_path, capsys, how
):
    arrays, meta = stored
    path = _write(tmp_path / f"{how}.npz", _unusable(arrays, how), meta)
    p, env = tiny_run
    demos = winjax.demos.read_demos(path)
    on = replay_env(replay_config(demos, env.config.scene, path))  # the one the loader uses
    problems = validate(on, demos)[0].problems
    assert problems, f"{how}: the validator found nothing wrong"
    rc, err, _ = _error_line(capsys, _train(path, tmp_path / "run"))
    assert rc == 2 and len(err) == 1 and err[0].startswith(f"winjax: error: {path}: field 'episode 0': ")
    assert "; ".join(problems) in err[0]
    rc, err, out = _error_line(capsys, ["demos", "check", path])
    assert rc == 1 and not err and problems[0] in out
    assert not os.path.exists(tmp_path / "run")
    demo_set = winjax.load_demos(path, env, p.ppo, p.hp, allow_unvalidated=True)
    assert demo_set.num_demos == 1 and isinstance(demo_set.obs, jax.Array)


# -- folders, manifests and the scene ---------------------------------------------------------------


def test_a_folder_without_a_manifest_loads_and_a_manifest_is_checked(short_demo, stored, tiny_run, tmp_path):
    p, env = tiny_run
    folder = tmp_path / "mine"
    a = save_demos(str(folder / "a.npz"), short_demo[0])
    shutil.copy(a, folder / "b.npz")
    demo_set = winjax.load_demos(str(folder), env, p.ppo, p.hp)
    assert demo_set.num_demos == 2 and demo_set.obs.shape == (2, 4, env.observation_size)
    assert isinstance(demo_set.obs, jax.Array) and demo_set.starts is not None
    np.testing.assert_array_equal(np.asarray(demo_set.obs[0, 0]), np.asarray(demo_set.obs[1, 0]))  # s_0
    checked = check_demos(str(folder), env)
    assert [s for s, _ in checked.sources] == [a, str(folder / "b.npz")]
    assert all(r.usable for r in checked.reports)

    manifest = folder / MANIFEST
    manifest.write_text(json.dumps({"files": [{"file": "b.npz", "sha256": sha256(a)}]}))
    assert winjax.load_demos(str(folder), env, p.ppo, p.hp).num_demos == 1  # the manifest's list only
    manifest.write_text(json.dumps({"files": [{"file": "b.npz", "sha256": "0" * 64}]}))
    with pytest.raises(DemoError) as e:
        winjax.load_demos(str(folder), env, p.ppo, p.hp)
    assert e.value.source == str(folder / "b.npz") and e.value.field == "sha256"
    for bad, field in (
        ("{not json", "file"),
        ('{"files": []}', "files"),
        ('{"files": [{"file": "../x.npz"}]}', "files[0].file"),
    ):
        manifest.write_text(bad)
        with pytest.raises(DemoError) as e:
            winjax.load_demos(str(folder), env, p.ppo, p.hp)
        assert e.value.source == str(manifest) and e.value.field == field
    os.remove(manifest)
    # One folder is one set on one env: its files must agree on the task settings.
    arrays, meta = stored
    meta = json.loads(json.dumps(meta))
    meta["env"]["step_penalty"] = -0.01
    other = _write(folder / "c.npz", arrays, meta)
    with pytest.raises(DemoError) as e:
        winjax.load_demos(str(folder), env, p.ppo, p.hp)
    assert e.value.source == other and e.value.field == "metadata.env.step_penalty" and a in e.value.expected
    for f in ("a.npz", "b.npz", "c.npz"):
        (folder / f).unlink()
    with pytest.raises(DemoError, match="a folder holding .npz demonstration files"):
        winjax.load_demos(str(folder), env, p.ppo, p.hp)


def test_metadata_is_checked_against_the_scene_it_claims(stored, tiny_run, tmp_path):
    """The 60 Hz scene's hash with a 30 Hz claim (and a physics step to match) is refused."""
    arrays, meta = stored
    p, env = tiny_run
    meta = json.loads(json.dumps(meta))
    meta["scene"].update(control_dt=1 / 30, physics_dt=1 / 120)
    meta["control_dt"] = 1 / 30
    assert meta["scene_hash"] == env.scene.config_hash
    path = _write(tmp_path / "30hz.npz", arrays, meta)
    with pytest.raises(DemoError) as e:
        winjax.load_demos(path, env, p.ppo, p.hp, allow_unvalidated=True)
    assert e.value.field == "metadata.scene.physics_dt" and "0.00833" in e.value.found
    # The scene the training env builds is the one compared: another scene refuses the same file.
    other = dataclasses.replace(env.config, scene=SceneConfig(window_mass=7.5))
    good = _write(tmp_path / "good.npz", *stored)
    with pytest.raises(DemoError, match="scene_hash"):
        winjax.load_demos(good, winjax.make_env(other), p.ppo, p.hp)


def test_training_env_must_move_the_joints_as_the_recording_did(stored, tiny_run, tmp_path):
    p, env = tiny_run
    slow = winjax.make_env(dataclasses.replace(env.config, action_scale=0.5))
    path = _write(tmp_path / "good.npz", *stored)
    with pytest.raises(DemoError) as e:
        winjax.load_demos(path, slow, p.ppo, p.hp)
    assert e.value.field == "metadata.env.action_scale" and e.value.found == "1.0"


# -- files of DemoSet rows ------------------------------------------------------------------------


def _demo_set_file(path, env, **changes) -> str:
    d, t = 2, 5
    rng = np.random.default_rng(0)
    arrays = dict(
        obs=rng.normal(size=(d, t, env.observation_size)).astype(np.float32),
        next_obs=rng.normal(size=(d, t, env.observation_size)).astype(np.float32),
        action=rng.uniform(-1, 1, (d, t, 7)).astype(np.float32),
        reward=np.zeros((d, t), np.float32),
        value=np.zeros((d, t), np.float32),
        log_prob=np.full((d, t), np.log(0.75), np.float32),
        mask=np.arange(t)[None] < np.array([[5], [3]]),
    )
    arrays.update(changes)
    _write_npz(str(path), {k: v for k, v in arrays.items() if v is not None})
    return str(path)


def test_a_file_of_demoset_rows_is_checked_and_traces_in_the_learner(tiny_run, tmp_path, capsys):
    from winjax.ppo import make_ppo

    p, env = tiny_run
    path = _demo_set_file(tmp_path / "rows.npz", env)
    for argv in (_train(path, tmp_path / "run"), ["demos", "check", path]):
        rc, err, _ = _error_line(capsys, argv)
        assert (
            rc == 2
            and len(err) == 1
            and f"{path}: field 'file'" in err[0]
            and "--allow-unvalidated" in err[0]
        )
    assert not os.path.exists(tmp_path / "run")
    demo_set = winjax.load_demos(path, env, p.ppo, p.hp, allow_unvalidated=True)
    assert all(isinstance(x, jax.Array) for x in jax.tree.leaves(demo_set))

    def update(demos):
        ppo = make_ppo(env, p.ppo, demos)

        def step(key, hp):
            return ppo.update(ppo.init(key, hp), hp, ppo.prepare_demos(hp))[1]

        return jax.eval_shape(step, jax.random.key(0), p.hp)  # traced with hp traced, as train() does

    update(demo_set)
    with pytest.raises(jax.errors.TracerArrayConversionError):  # what host arrays did
        update(jax.tree.map(np.asarray, demo_set))

    bad = {
        "obs": dict(obs=np.zeros((2, 5, 21), np.float32)),
        "action": dict(action=np.full((2, 5, 7), 2.0, np.float32)),
        "reward": dict(reward=np.full((2, 5), np.nan, np.float32)),
        "mask": dict(mask=np.array([[True, False, True, True, True]] * 2)),
        "value": dict(value=None),
        "log_prob": dict(log_prob=np.zeros((2, 5), np.float64)),
    }
    for field, change in bad.items():
        with pytest.raises(DemoError) as e:
            winjax.load_demos(
                _demo_set_file(tmp_path / f"{field}.npz", env, **change),
                env,
                p.ppo,
                p.hp,
                allow_unvalidated=True,
            )
        assert e.value.field == field, str(e.value)
    reset = dataclasses.replace(p.ppo, demo_strategy="reset")
    with pytest.raises(DemoError, match="reset strategy"):
        winjax.load_demos(path, env, reset, p.hp, allow_unvalidated=True)
    assert set(DEMOSET_FIELDS) == {f.name for f in dataclasses.fields(winjax.DemoSet)} - {
        "starts",
        "start_mask",
        "start_progress",
    }


def test_the_old_names_are_thin_aliases(tiny_run, tmp_path):
    from winjax.train_cli import load_demo_set

    p, env = tiny_run
    path = _demo_set_file(tmp_path / "rows.npz", env)
    with pytest.warns(DeprecationWarning), pytest.raises(DemoError, match="--allow-unvalidated"):
        load_demo_set(path, env, p.ppo, p.hp)
    assert winjax.demos.load_demos is winjax.load_demos
    from winjax.experiments import run

    assert not hasattr(run, "load_demos")  # its one converter is winjax.load_demos
