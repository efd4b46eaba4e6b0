"""The program store (rgbnir_jax/cli/program_store.py): a traced program kept on disk is called again without
tracing, gives the jitted function's results, and is keyed by everything that makes it."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rgbnir_jax.cli import program_store, stored_program
from rgbnir_jax.cli.program_store import stored_jit


@pytest.fixture
def store(tmp_path):
    folder = program_store.enable_program_store(tmp_path / "programs")
    yield folder
    program_store.disable_program_store()


def _counting(traces: list):
    def f(params, x, init=None):
        traces.append(x.shape)  # runs once per trace, never when a stored program is called
        y = jnp.tanh(params["w"] * x + params["b"])
        return {"y": y if init is None else y + init, "key": jax.random.split(params["key"])[0], "none": None}
    return f


def _programs(folder):
    return sorted(folder.glob("*.jaxprog"))


def _executables(folder):
    return sorted(folder.glob("*.jaxexe"))


def _params():
    return {"w": jnp.arange(1.0, 4.0), "b": jnp.float32(0.5), "key": jax.random.key(3)}


def test_a_second_process_calls_the_stored_program_without_tracing(store):
    traces = []
    x = jnp.linspace(-1, 1, 3)
    first = stored_jit(_counting(traces), name="jit(f)", static="v1")
    a, a_init = first(_params(), x), first(_params(), x, init=jnp.ones(3))
    assert len(traces) == 2 and len(_programs(store)) == 2  # with and without init: two programs
    assert len(_executables(store)) == 2  # and their executables

    again = stored_jit(_counting(traces), name="jit(f)", static="v1")  # a new process's function
    b, b_init = again(_params(), x), again(_params(), x, init=jnp.ones(3))
    assert len(traces) == 2  # nothing traced: both came from the files
    plain = jax.jit(_counting([]))(_params(), x)
    np.testing.assert_array_equal(b["y"], plain["y"])
    np.testing.assert_array_equal(a["y"], b["y"])
    np.testing.assert_array_equal(b_init["y"], plain["y"] + 1)
    assert b["none"] is None
    np.testing.assert_array_equal(jax.random.key_data(b["key"]), jax.random.key_data(plain["key"]))


@pytest.mark.parametrize("change", ["static", "shape", "dtype", "name"])
def test_a_different_program_is_traced_and_stored_apart(store, change):
    traces = []
    stored_jit(_counting(traces), name="jit(f)", static="v1")(_params(), jnp.zeros(3))
    static, name = ("v2" if change == "static" else "v1"), ("jit(g)" if change == "name" else "jit(f)")
    x = {"shape": jnp.zeros((2, 3)), "dtype": jnp.zeros(3, jnp.bfloat16)}.get(change, jnp.zeros(3))
    stored_jit(_counting(traces), name=name, static=static)(_params(), x)
    assert len(traces) == 2 and len(_programs(store)) == 2 and len(_executables(store)) == 2


def test_without_the_store_it_is_jax_jit(tmp_path):
    program_store.disable_program_store()
    traces = []
    fn = stored_jit(_counting(traces), name="jit(f)", static="v1")
    fn(_params(), jnp.zeros(3))
    fn(_params(), jnp.zeros(3))
    assert len(traces) == 1 and fn._cache_size() == 1  # the jitted function's own cache, no files
    assert program_store.program_store_dir() is None


def test_an_unreadable_file_is_exported_again(store):
    traces = []
    stored_jit(_counting(traces), name="jit(f)", static="v1")(_params(), jnp.zeros(3))
    (path,) = _programs(store)
    path.write_bytes(b"truncated")
    out = stored_jit(_counting(traces), name="jit(f)", static="v1")(_params(), jnp.zeros(3))
    assert len(traces) == 2
    np.testing.assert_allclose(out["y"], np.tanh(0.5), rtol=1e-6)
    assert path.read_bytes() != b"truncated"  # written again, whole
    assert stored_jit(_counting(traces), name="jit(f)", static="v1")(_params(), jnp.zeros(3)) is not None
    assert len(traces) == 2


def test_lowered_and_compiled_with_donation_take_the_original_arguments(store):
    def step(state, batch):
        return {"w": state["w"] - 0.1 * batch.sum(), "n": state["n"] + 1}, {"loss": (state["w"] ** 2).sum()}

    state = {"w": jnp.ones(4), "n": jnp.int32(0)}
    for _ in range(2):  # exported, then from the file
        compiled = stored_jit(step, name="step", static="s", donate_argnums=0).lower(state, jnp.ones(2)).compile()
        state, metrics = compiled({"w": jnp.ones(4), "n": jnp.int32(0)}, jnp.ones(2))
        np.testing.assert_allclose(state["w"], 0.8)
        assert int(state["n"]) == 1 and float(metrics["loss"]) == 4.0
    assert len(_programs(store)) == 1 and len(_executables(store)) == 1
    donated = {"w": jnp.ones(4), "n": jnp.int32(0)}
    compiled(donated, jnp.ones(2))
    assert donated["w"].is_deleted()  # the state's buffers were donated, as with jax.jit(donate_argnums=0)


def test_inside_another_transformation_it_is_the_jitted_function(store):
    traces = []
    fn = stored_jit(_counting(traces), name="jit(f)", static="v1")
    batched = jax.vmap(lambda x: fn(_params(), x)["y"])(jnp.zeros((2, 3)))
    np.testing.assert_allclose(batched, np.tanh(0.5), rtol=1e-6)
    grad = jax.grad(lambda x: fn(_params(), x)["y"].sum())(jnp.zeros(3))
    np.testing.assert_allclose(grad, np.arange(1.0, 4.0) * (1 - np.tanh(0.5) ** 2), rtol=1e-5)
    assert not os.listdir(store)  # nothing exported from a tracer


def test_a_rendered_frame_of_the_built_in_sequence_is_read_back(store, monkeypatch):
    from rgbnir_jax.evaluation import sequence as seq
    sequence = seq.ProceduralSequence(1, size=(48, 64), conditions=("night",), lidar_points=5)
    first = sequence[0]
    assert len([p for p in store.iterdir() if p.name.startswith("procedural_frame-")]) == 1
    monkeypatch.setattr(seq, "render_stereo", lambda *a, **k: pytest.fail("rendered again"))
    again = sequence[0]
    assert again["frame_id"] == "night-000" and again["calibration"]["fx"] == first["calibration"]["fx"]
    for key in ("rgb_left", "nir_right", "disparity", "lidar_uvd"):
        np.testing.assert_array_equal(again[key], first[key])
    other = seq.ProceduralSequence(1, size=(48, 64), conditions=("night",), lidar_points=6)
    with pytest.raises(pytest.fail.Exception, match="rendered again"):
        other[0]  # other settings: another frame


def test_a_missing_serializer_is_said_once_and_runs_the_plain_jit(store, monkeypatch):
    class NoSerializer:  # jax.export without flatbuffers: serialize() raises ImportError
        @staticmethod
        def export(fn):
            def exported(*leaves):
                raise ImportError("Please install 'flatbuffers' in order to use Exported serialization")
            return exported
    monkeypatch.setattr(program_store, "jax_export", NoSerializer)
    program_store._warn_once.cache_clear()
    traces = []
    with pytest.warns(RuntimeWarning, match="program store is off: Please install 'flatbuffers'"):
        out = stored_jit(_counting(traces), name="jit(f)", static="v1")(_params(), jnp.zeros(3))
    np.testing.assert_allclose(out["y"], np.tanh(0.5), rtol=1e-6)
    assert list(store.iterdir()) == []


def test_a_second_process_loads_the_executable_without_lowering_or_compiling(store, monkeypatch):
    x = jnp.linspace(-1, 1, 3)
    first = stored_jit(_counting([]), name="jit(f)", static="v1")(_params(), x)
    loaded = []
    jax.monitoring.register_event_listener(
        lambda event, **kw: loaded.append(event) if event == program_store.EXECUTABLE_LOADED_EVENT else None)
    monkeypatch.setattr(stored_program.StoredProgram, "_compile", lambda *a: pytest.fail("compiled again"))
    again = stored_jit(_counting([]), name="jit(f)", static="v1")(_params(), x)
    assert loaded == [program_store.EXECUTABLE_LOADED_EVENT]
    np.testing.assert_array_equal(again["y"], first["y"])


def test_an_unreadable_executable_is_compiled_and_kept_again(store):
    stored_jit(_counting([]), name="jit(f)", static="v1")(_params(), jnp.zeros(3))
    (path,) = _executables(store)
    path.write_bytes(b"truncated")
    out = stored_jit(_counting([]), name="jit(f)", static="v1")(_params(), jnp.zeros(3))
    np.testing.assert_allclose(out["y"], np.tanh(0.5), rtol=1e-6)
    assert path.read_bytes() != b"truncated"


def test_another_machine_keeps_its_own_executable(store, monkeypatch):
    stored_jit(_counting([]), name="jit(f)", static="v1")(_params(), jnp.zeros(3))
    monkeypatch.setattr(stored_program, "_machine", lambda: "another CPU")
    stored_jit(_counting([]), name="jit(f)", static="v1")(_params(), jnp.zeros(3))
    assert len(_programs(store)) == 1 and len(_executables(store)) == 2


def test_a_program_with_lapack_calls_keeps_no_executable(store):
    a = jnp.asarray([[3.0, 1.0], [1.0, 2.0]])
    for _ in range(2):  # exported, then from the file (lowered again: LAPACK's set-up comes with it)
        values = stored_jit(lambda m: jnp.linalg.eigh(m)[0], name="eigh", static="")(a)
        np.testing.assert_allclose(values, np.linalg.eigvalsh(np.asarray(a)), rtol=1e-5)
    assert len(_programs(store)) == 1 and _executables(store) == []
