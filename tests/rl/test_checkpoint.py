"""Checkpoints without pickle: damaged, foreign and old files are refused untouched."""

import hashlib
import io
import json
import math
import pickle
import shutil

import jax
import numpy as np
import pytest

import vimpc
from vimpc import cli
from vimpc.rl import LoopConfig
from vimpc.rl import checkpoint as ckpt
from vimpc.rl.loop import setup


class _Planted:
    """Unpickling this creates ``path``: proof that a loader ran pickled code."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def digests(path):
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in path.iterdir()}


@pytest.fixture
def run(tiny_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(tiny_run, out)
    return out


def resume(run, capsys):
    code = cli.main(["train", "--resume", str(run)])
    return code, capsys.readouterr().err


def manifest(run):
    return json.loads((run / ckpt.CHECKPOINT).read_text())


def data_file(run):
    return run / manifest(run)["data"]


def replace_data(run, data):
    # A new data file with a manifest that vouches for it (sha256 and size).
    meta = manifest(run)
    data_file(run).write_bytes(data)
    meta.update(bytes=len(data), sha256=hashlib.sha256(data).hexdigest())
    (run / ckpt.CHECKPOINT).write_text(json.dumps(meta))


def npz_bytes(**arrays):
    handle = io.BytesIO()
    np.savez(handle, **arrays)
    return handle.getvalue()


def test_a_run_holds_one_manifest_and_one_data_file(tiny_run):
    meta = manifest(tiny_run)
    assert meta["format"] == ckpt.FORMAT and meta["version"] == ckpt.FORMAT_VERSION
    assert meta["episode"] == 3
    data = (tiny_run / meta["data"]).read_bytes()
    assert meta["sha256"] == hashlib.sha256(data).hexdigest()
    assert meta["bytes"] == len(data)
    assert ckpt.data_files(tiny_run) == [tiny_run / meta["data"]]
    assert not (tiny_run / ckpt.LEGACY_CHECKPOINT).exists()
    assert not [f for f in tiny_run.iterdir() if f.name.endswith(".tmp")]


def _rng_bytes(size):
    return np.random.default_rng(0).bytes(size)


# Each damage edits a copy of the tiny run and returns the file that the one-line
# message must name and a phrase of that message.
DAMAGES = {}


def damage(fn):
    DAMAGES[fn.__name__.replace("_", " ")] = fn
    return fn


@damage
def manifest_empty(run):
    (run / ckpt.CHECKPOINT).write_bytes(b"")
    return ckpt.CHECKPOINT, "not a vimpc checkpoint manifest"


@damage
def manifest_truncated(run):
    text = (run / ckpt.CHECKPOINT).read_bytes()
    (run / ckpt.CHECKPOINT).write_bytes(text[: len(text) // 2])
    return ckpt.CHECKPOINT, "not a vimpc checkpoint manifest"


@damage
def manifest_random_bytes(run):
    (run / ckpt.CHECKPOINT).write_bytes(_rng_bytes(300))
    return ckpt.CHECKPOINT, "not a vimpc checkpoint manifest"


@damage
def manifest_foreign(run):
    # Another JSON file of the run in the manifest's place.
    shutil.copyfile(run / "config.json", run / ckpt.CHECKPOINT)
    return ckpt.CHECKPOINT, "not a vimpc checkpoint manifest"


@damage
def manifest_of_another_version(run):
    (run / ckpt.CHECKPOINT).write_text(json.dumps({**manifest(run), "version": 3}))
    return ckpt.CHECKPOINT, "format version 3; this vimpc reads version 2"


@damage
def manifest_naming_a_file_outside_the_run(run):
    outside = {**manifest(run), "data": "../checkpoint-0123456789abcdef.npz"}
    (run / ckpt.CHECKPOINT).write_text(json.dumps(outside))
    return ckpt.CHECKPOINT, "damaged checkpoint manifest"


@damage
def data_empty(run):
    data_file(run).write_bytes(b"")
    return data_file(run).name, "does not match its manifest"


@damage
def data_truncated(run):
    data_file(run).write_bytes(data_file(run).read_bytes()[:-100])
    return data_file(run).name, "does not match its manifest"


@damage
def data_random_bytes(run):
    data_file(run).write_bytes(_rng_bytes(data_file(run).stat().st_size))
    return data_file(run).name, "does not match its manifest"


@damage
def data_with_one_bit_flipped(run):
    data = bytearray(data_file(run).read_bytes())
    data[len(data) // 2] ^= 0x01
    data_file(run).write_bytes(bytes(data))
    return data_file(run).name, "does not match its manifest"


@damage
def data_missing(run):
    name = data_file(run).name
    (run / name).unlink()
    return name, "is missing"


@damage
def data_foreign_with_a_matching_manifest(run):
    replace_data(run, npz_bytes(weights=np.arange(5.0)))
    return data_file(run).name, "not a vimpc checkpoint data file"


@damage
def data_random_with_a_matching_manifest(run):
    replace_data(run, _rng_bytes(4000))
    return data_file(run).name, "not a vimpc checkpoint data file"


@pytest.mark.parametrize("damage", list(DAMAGES), ids=list(DAMAGES))
def test_a_damaged_checkpoint_is_refused_with_one_line_and_left_as_it_is(
    run, capsys, damage
):
    name, phrase = DAMAGES[damage](run)
    before = digests(run)
    code, err = resume(run, capsys)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("vimpc train: error:"), err
    assert name in err and phrase in err, err
    assert digests(run) == before  # nothing written, nothing removed


def test_pickled_objects_in_the_data_are_refused_without_running(run, capsys):
    planted = run.parent / "planted"
    name = data_file(run).name
    replace_data(run, npz_bytes(episode=np.array([_Planted(planted)], dtype=object)))
    before = digests(run)
    code, err = resume(run, capsys)
    assert code == 2 and err.count("\n") == 1
    assert name in err and "not a vimpc checkpoint data file" in err
    assert not planted.exists()
    assert digests(run) == before


def test_a_format_1_pickle_is_refused_without_being_read(run, capsys):
    planted = run.parent / "planted"
    ckpt.remove(run)
    (run / ckpt.LEGACY_CHECKPOINT).write_bytes(pickle.dumps(_Planted(planted)))
    before = digests(run)
    code, err = resume(run, capsys)
    assert code == 2 and err.count("\n") == 1
    assert ckpt.LEGACY_CHECKPOINT in err and "no longer loaded" in err
    assert not planted.exists()
    assert digests(run) == before
    with pytest.raises(ValueError, match="no longer loaded"):
        vimpc.load(run)
    # A new run is not started over it either.
    argv = ["train", "--task", "cartpole_swingup", "--planner", "pets"]
    assert cli.main([*argv, "--out", str(run)]) == 2
    assert "already holds a run" in capsys.readouterr().err


def test_the_documented_conversion_of_a_format_1_checkpoint(run, tiny_run):
    # A format-1 pickle as vimpc 0.1 wrote it, from the tiny run's checkpoint.
    config = json.loads((run / "config.json").read_text())["config"]
    loaded = vimpc.load(tiny_run)
    episode, key, model, opt_state, buffer, metrics = ckpt.load(
        tiny_run,
        config,
        loaded.model,
        setup(LoopConfig.from_dict(config)).opt_state,
    )
    record = {
        "version": 1,
        "config": config,
        "episode": episode,
        "key": np.asarray(jax.random.key_data(key)),
        "model": [np.asarray(x) for x in jax.tree.leaves(model)],
        "opt_state": [np.asarray(x) for x in jax.tree.leaves(opt_state)],
        "buffer": buffer,
        "metrics": metrics,
    }
    ckpt.remove(run)
    (run / ckpt.LEGACY_CHECKPOINT).write_bytes(pickle.dumps(record, protocol=4))

    # The snippet of docs/mbrl.md (section "Run directories"), with its path.
    from vimpc.rl import checkpoint

    path = run
    with open(path / "checkpoint.pkl", "rb") as handle:
        old = pickle.load(handle)  # runs any code in the file: trusted files only
    checkpoint.save(path, {**old, "key": jax.random.wrap_key_data(old["key"])})
    (path / "checkpoint.pkl").unlink()

    converted = vimpc.load(run)
    assert converted.episode == loaded.episode == 3
    for a, b in zip(
        jax.tree.leaves(converted.model), jax.tree.leaves(loaded.model), strict=True
    ):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(converted.buffer.actions, loaded.buffer.actions)
    np.testing.assert_array_equal(converted.returns, loaded.returns)


def _payload(episode, metrics=()):
    return {
        "config": LoopConfig().to_dict(),
        "episode": episode,
        "key": jax.random.key(episode),
        "model": {"w": np.full((2, 3), episode, np.float32)},
        "opt_state": (np.zeros((), np.int32),),
        "buffer": {"states": np.zeros((episode, 2), np.float32)},
        "metrics": list(metrics),
    }


def _load(path):
    return ckpt.load(
        path,
        LoopConfig().to_dict(),
        {"w": np.zeros((2, 3), np.float32)},
        (np.zeros((), np.int32),),
        {"states": np.zeros((0, 2), np.float32)},
    )


def test_metrics_round_trip_exactly_including_nan(tmp_path):
    rows = [{"kind": "mpc", "return": 0.1 + 0.2, "holdout_mse": math.nan, "n": 3}]
    ckpt.save(tmp_path, _payload(2, rows))
    episode, key, model, (count,), buffer, metrics = _load(tmp_path)
    assert episode == 2 and metrics[0]["return"] == 0.1 + 0.2
    assert math.isnan(metrics[0]["holdout_mse"]) and metrics[0]["n"] == 3
    np.testing.assert_array_equal(model["w"], np.full((2, 3), 2.0, np.float32))
    assert count.dtype == np.int32 and buffer["states"].shape == (2, 2)
    np.testing.assert_array_equal(
        jax.random.key_data(key), jax.random.key_data(jax.random.key(2))
    )
    # The manifest is strict JSON (the NaN lives in the data file).
    json.loads(
        (tmp_path / ckpt.CHECKPOINT).read_text(),
        parse_constant=lambda c: pytest.fail(f"non-strict JSON: {c}"),
    )


def test_a_kill_between_data_and_manifest_leaves_the_previous_checkpoint(
    tmp_path, monkeypatch
):
    ckpt.save(tmp_path, _payload(1))
    first = ckpt.data_files(tmp_path)

    class Killed(BaseException):
        pass

    def killed(*args, **kwargs):
        raise Killed

    with monkeypatch.context() as patch:
        patch.setattr(ckpt, "write_json", killed)  # the manifest is never written
        with pytest.raises(Killed):
            ckpt.save(tmp_path, _payload(2))
    assert len(ckpt.data_files(tmp_path)) == 2  # the new data, not yet committed
    assert _load(tmp_path)[0] == 1
    # The next save commits its own data and removes both older files.
    new = ckpt.save(tmp_path, _payload(3))
    assert ckpt.data_files(tmp_path) == [new] and new not in first
    assert _load(tmp_path)[0] == 3
    assert sorted(f.name for f in tmp_path.iterdir()) == sorted(
        [ckpt.CHECKPOINT, new.name]
    )


def test_a_buffer_of_another_shape_is_refused(tmp_path):
    payload = _payload(1)
    payload["buffer"] = {"states": np.zeros((1, 5), np.float32)}
    ckpt.save(tmp_path, payload)
    with pytest.raises(ValueError, match=r"buffer's 'states' has shape \(1, 5\)"):
        _load(tmp_path)
