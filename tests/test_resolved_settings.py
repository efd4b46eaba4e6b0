""""auto" is resolved once, where a model or run is set up: the loaders and the trainer turn it into concrete
values, which are what the model reports, the trainer prints and the run records; below that setup the
networks and the program cache take only a resolved `Kernels`, and a set's name handed to them is refused.

The machine is patched (backend, CPU features) so that "auto" has one known answer on any CPU."""

import json

import jax.numpy as jnp
import pytest

import rgbnir_jax
from rgbnir_jax.evaluation.methods import MethodRunner
from rgbnir_jax.inference.programs import compiled_program
from rgbnir_jax.inference.registry import model_kind
from rgbnir_jax.models.attention import make_fusion
from rgbnir_jax.models.encoders import BasicEncoder
from rgbnir_jax.models.layers import Conv2d, norm2d
from rgbnir_jax.models.raft_stereo import RAFTStereo
from rgbnir_jax.models.residual import ResidualBlock
from rgbnir_jax.ops import XLA, Kernels, kernels as kernel_sets, machine
from train_helpers import tiny_config

TINY = rgbnir_jax.RAFTStereoConfig(hidden_dims=(16, 16, 16), n_gru_layers=1, n_downsample=3, corr_levels=2,
                                   corr_radius=2, shared_backbone=True)


@pytest.fixture
def accelerator(monkeypatch):
    """A machine whose "auto" is the xla set in bfloat16 (the answer on an accelerator)."""
    monkeypatch.setattr(kernel_sets, "backend", lambda: "gpu")
    monkeypatch.setattr(machine, "backend", lambda: "gpu")


@pytest.fixture
def plain_cpu(monkeypatch):
    """A CPU without fast bfloat16 products: "auto" is the cpu set in float32, with XLA's own convolutions."""
    plain = machine.CPUFeatures(name="plain", vendor="GenuineIntel", family=6)
    for module in (kernel_sets, machine):
        monkeypatch.setattr(module, "backend", lambda: "cpu")
        monkeypatch.setattr(module, "cpu_features", lambda *args: plain)


def test_a_loaded_model_holds_and_records_the_resolved_values(accelerator):
    with pytest.warns(rgbnir_jax.RandomWeightsWarning):
        model = rgbnir_jax.load_stereo_model(None, TINY, compute_dtype="auto", kernels="auto")
    assert isinstance(model.kernels, Kernels)
    assert (model.kernels.name, model.kernels.dtype, model.compute_dtype) == ("xla", jnp.bfloat16, "bfloat16")
    assert model.kernels is XLA.with_dtype("bfloat16")  # one object per set and precision
    assert "compute_dtype='bfloat16'" in repr(model)
    identity = MethodRunner({"raft": model}).model_identity("raft")  # what eval's run.json records
    assert (identity["dtype"], identity["kernels"]) == ("bfloat16", "xla")


def test_the_trainer_prints_and_records_the_resolved_values(plain_cpu, tmp_path, capsys):
    from rgbnir_jax.training.loop import train

    config = tiny_config(compute_dtype="auto", kernels="auto", num_steps=1, checkpoint_every=1)
    train(config, tmp_path)
    line = next(l for l in capsys.readouterr().err.splitlines() if l.startswith("raft_stereo: compute_dtype"))
    assert line == ("raft_stereo: compute_dtype float32 (auto), kernels cpu (auto) "
                    "(hand-written gradients; XLA's own convolutions)")
    recorded = json.loads((tmp_path / "config.json").read_text())
    assert (recorded["compute_dtype"], recorded["kernels"]) == ("float32", "cpu")
    assert '"auto"' not in (tmp_path / "config.json").read_text()  # the tiny config has no other "auto"
    assert (config.compute_dtype, config.kernels) == ("float32", "cpu")  # resolved in the config it was given



def test_run_json_records_the_resolved_values_the_trainer_prints(accelerator, tmp_path, capsys):
    from rgbnir_jax.training.loop import train

    train(tiny_config(compute_dtype="auto", kernels="auto"), tmp_path, stop_after_steps=1)
    line = next(l for l in capsys.readouterr().err.splitlines() if l.startswith("raft_stereo: compute_dtype"))
    assert line == "raft_stereo: compute_dtype bfloat16 (auto), kernels xla (auto) (lax operations, JAX's autodiff)"
    run = json.loads((tmp_path / "run.json").read_text())
    assert (run["compute_dtype"], run["kernels"], run["kernel_formulation"]) == (
        "bfloat16", "xla", "lax operations, JAX's autodiff")
    recorded = json.loads((tmp_path / "config.json").read_text())
    assert (recorded["compute_dtype"], recorded["kernels"]) == ("bfloat16", "xla")


REFUSED = {
    "RAFTStereo": lambda k: RAFTStereo(TINY, kernels=k),
    "BasicEncoder": lambda k: BasicEncoder(output_dim=32, kernels=k),
    "ResidualBlock": lambda k: ResidualBlock(8, 8, kernels=k),
    "Conv2d": lambda k: Conv2d(8, 3, kernels=k),
    "make_fusion": lambda k: make_fusion("bAFF", 8, kernels=k),
    "norm2d": lambda k: norm2d("instance", kernels=k),
    "module_with": lambda k: model_kind("raft_stereo").module_with(TINY, k),
    "compiled_program": lambda k: compiled_program("raft_stereo", TINY, k),
}


@pytest.mark.parametrize("name", list(REFUSED))
@pytest.mark.parametrize("kernels", ["auto", "cpu"])
def test_below_the_setup_a_kernel_set_name_is_refused(name, kernels):
    with pytest.raises(ValueError, match="kernels must be a resolved rgbnir_jax.ops.Kernels"):
        REFUSED[name](kernels)


def test_a_kernel_set_takes_only_a_resolved_precision():
    assert XLA.with_dtype(jnp.bfloat16).dtype == jnp.bfloat16 and XLA.with_dtype("float32") is XLA
    for bad in ("auto", "float16"):
        with pytest.raises(ValueError, match="dtype must be one of float32, bfloat16"):
            XLA.with_dtype(bad)


def test_the_networks_parts_take_their_options_by_keyword():
    assert ResidualBlock(8, 16, norm_fn="instance", stride=2).stride == 2
    with pytest.raises(TypeError):
        ResidualBlock(8, 16, "instance", 2)
    with pytest.raises(TypeError):
        RAFTStereo(TINY, True)
