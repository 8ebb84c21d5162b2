"""Checkpoint files: round trip, corruption and incompatibility are refused with a clear message."""

import jax.numpy as jnp
import numpy as np
import pytest

from salamander_mjx import checkpoint


def _state(n=4):
    return {
        "actor": [jnp.arange(6.0).reshape(2, 3)],
        "buf": {"pos": jnp.int32(3), "data": jnp.ones((n, 2))},
        "key": jnp.array([1, 2], jnp.uint32),
    }


def test_roundtrip_bitwise_and_latest(tmp_path):
    s = _state()
    checkpoint.save(tmp_path, 1, s, {"a": 1})
    p = checkpoint.save(tmp_path, 2, s, {"a": 1})
    checkpoint.save(tmp_path, 3, s, {"a": 1})
    assert checkpoint.latest(tmp_path).name == "ckpt_00000003.npz"
    assert not p.with_name("ckpt_00000001.npz").exists()  # only the newest two are kept
    out, manifest = checkpoint.load(checkpoint.latest(tmp_path), s)
    assert manifest["chunk"] == 3 and manifest["config"] == {"a": 1}
    for a, b in zip(np.asarray(out["buf"]["data"]), np.asarray(s["buf"]["data"])):
        np.testing.assert_array_equal(a, b)
    assert out["key"].dtype == np.uint32


def test_corrupt_file_refused(tmp_path):
    p = checkpoint.save(tmp_path, 1, _state(), {})
    p.write_bytes(p.read_bytes() + b"junk")
    with pytest.raises(ValueError, match="corrupt"):
        checkpoint.load(p, _state())


def test_incompatible_shape_names_the_leaf(tmp_path):
    p = checkpoint.save(tmp_path, 1, _state(n=4), {})
    with pytest.raises(ValueError, match=r"incompatible leaf buf/data: .*\[4, 2\].*\[8, 2\]"):
        checkpoint.load(p, _state(n=8))


def test_incompatible_structure_refused(tmp_path):
    p = checkpoint.save(tmp_path, 1, _state(), {})
    other = _state()
    other["extra"] = jnp.zeros(1)
    with pytest.raises(ValueError, match="incompatible structure"):
        checkpoint.load(p, other)


def test_leaves_are_stored_and_read_by_name(tmp_path):
    """Leaves are stored under their key path joined by "/", and read back by that name."""
    p = checkpoint.save(tmp_path, 1, _state(n=4), {})
    names = checkpoint.leaf_names(_state(n=4))
    assert "buf/data" in names
    got = checkpoint.read_leaves(p, ["buf/data", "no/such/leaf"])
    assert set(got) == {"buf/data"} and got["buf/data"].shape == (4, 2)


def test_stages_reuse_a_finished_stage_only_for_the_same_inputs(tmp_path):
    """rundir.Stages (experiments.reproduce and compare save every stage with it): a stage is computed
    once and read back on a re-run with the same inputs, in its JSON form; other inputs compute it
    again; an exception saves nothing."""
    from salamander_mjx import rundir

    calls = []

    def stage(v):
        def fn():
            calls.append(v)
            return {"rows": (v, 2.5)}

        return fn

    a = rundir.Stages(tmp_path, {"config": {"seed": 0}, "episodes": 4})
    assert a.get("course", stage(1)) == {"rows": [1, 2.5]}
    again = rundir.Stages(tmp_path, {"episodes": 4, "config": {"seed": 0}})  # same inputs, other order
    assert again.get("course", stage(2)) == {"rows": [1, 2.5]} and calls == [1]
    assert again.timings["course"] == a.timings["course"]
    other = rundir.Stages(tmp_path, {"config": {"seed": 1}, "episodes": 4})
    assert other.get("course", stage(3)) == {"rows": [3, 2.5]} and calls == [1, 3]

    def boom():
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        other.get("heldout", boom)
    assert not (tmp_path / "stages" / "heldout.json").exists()


def test_stages_of_a_process_that_does_not_write(tmp_path):
    """Over several processes the others compute each stage with process 0 and save nothing; they
    get the same JSON form the writer reads back, and read what the writer saved."""
    import numpy as np

    from salamander_mjx import rundir

    value = {"rows": (np.float32(0.1), np.array([1.5, np.nan]), np.int64(3))}
    silent = rundir.Stages(tmp_path / "b", {"episodes": 4}, writes=False)
    assert silent.get("course", lambda: value) == rundir.Stages(tmp_path / "a", {"episodes": 4}).get(
        "course", lambda: value
    )
    assert not (tmp_path / "b").exists()
    reader = rundir.Stages(tmp_path / "a", {"episodes": 4}, writes=False)
    assert reader.get("course", lambda: pytest.fail("a saved stage is read, not computed")) == {
        "rows": [float(np.float32(0.1)), [1.5, None], 3]
    }
